"""The joint velocity command stays within the robot's limits by construction: for any finite
q (inside, just past or far past the joint limits), dq, cloud and gains, every joint's command
is finite and within dq_max, and a joint outside its range is driven back toward it."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import icf_jax as ij
from icf_jax.control import limit_command, make_params
from icf_jax.planners.reactive import Controller
from icf_jax.world.cloud import cloud_at
from icf_jax.world.scene import build_world

MODEL = ij.panda()
LO, HI = np.asarray(MODEL.q_lower, float), np.asarray(MODEL.q_upper, float)
DQ_MAX = np.asarray(MODEL.dq_max, float)


@pytest.fixture(scope="module")
def setup():
    sc = ij.load_scenario("static1-compact")
    world = build_world(sc)
    cloud = cloud_at(world.template, world.obstacles, 0.0)
    ctrls = {
        m: Controller(world.model, make_params(world.model, 1, m), sc.goal_pos, sc.goal_rot)
        for m in ("cf", "apf")
    }
    return sc, cloud, ctrls


def _check(out, q):
    out = np.asarray(out, float)
    assert np.all(np.isfinite(out)), out
    assert np.all(np.abs(out) <= DQ_MAX * (1 + 1e-5) + 1e-6), (out / DQ_MAX, q)
    # a joint past a limit never moves further out
    assert np.all(out[q > HI] <= 1e-6) and np.all(out[q < LO] >= -1e-6)


@pytest.mark.parametrize("past", [0.05, 0.3])
def test_start_past_a_limit_returns_at_legal_speed(setup, past):
    """The regression of "The paper's ICF as written": 0.05 rad past joint 0's upper limit gave
    -5.0 rad/s against dq_max = 2.175 rad/s."""
    sc, cloud, ctrls = setup
    q = np.asarray(sc.q_start, float).copy()
    q[0] = HI[0] + past
    for ctrl in ctrls.values():
        out = ctrl.command(q, np.zeros(7), cloud)
        _check(out, q)
        assert out[0] < -0.1  # driven back


finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(
    offset=st.lists(st.floats(-0.5, 0.5, width=32), min_size=7, max_size=7),
    absurd=st.integers(-1, 6),
    value=finite,
    # measured velocities up to absurd finite ones (1e30 rad/s gave a FloatingPointError: J dq
    # overflowed float32)
    dq=st.lists(
        st.one_of(st.floats(-50.0, 50.0, width=32), st.sampled_from([1e30, -1e30, 3e38])),
        min_size=7,
        max_size=7,
    ),
    method=st.sampled_from(["cf", "apf"]),
)
def test_command_is_finite_and_within_limits(setup, offset, absurd, value, dq, method):
    sc, cloud, ctrls = setup
    q = np.clip(np.asarray(sc.q_start, float) + np.asarray(offset), LO - 0.5, HI + 0.5)
    if absurd >= 0:
        q[absurd] = value  # far outside the range, up to 1e6 rad
    out = ctrls[method].command(q, np.asarray(dq, float), cloud)
    _check(out, q)


@settings(max_examples=200, deadline=None)
@given(
    qd=st.lists(
        st.floats(-1e30, 1e30, allow_nan=False, allow_infinity=False), min_size=7, max_size=7
    ),
    q=st.lists(finite, min_size=7, max_size=7),
)
def test_limit_command_alone(qd, q):
    """The limiter on its own, with commands up to 1e30 rad/s and positions up to 1e6 rad."""
    q32 = jnp.asarray(q, jnp.float32)
    out = limit_command(
        jnp.asarray(qd, jnp.float32),
        q32,
        MODEL.dq_max,
        MODEL.q_lower,
        MODEL.q_upper,
        jnp.float32(0.01),
    )
    _check(out, np.asarray(q, float))
