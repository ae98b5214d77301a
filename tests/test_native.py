"""The pre-planner's compiled checker (global_planning/native.py, sphere_check.c) against
independent references: MuJoCo's own kinematics and collision pipeline, the NumPy signed
distance, OMPL's segment count and a state-by-state loop over each motion."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import SHARED, needs_shared

import icf_jax as ij
from icf_jax.global_planning import native
from icf_jax.global_planning.ompl_plan import RESOLUTION, PlanRequest, plan
from icf_jax.global_planning.validity import SphereValidity, primitive_distance

pytestmark = pytest.mark.skipif(native.library() is None, reason="no C compiler")

# every shape, rotated, around the Panda's workspace
MIXED = [
    ij.Obstacle("box", (0.3, 0.02, 0.25), (0.5, 0.0, 0.45), (0.92388, 0.0, 0.0, 0.38268)),
    ij.Obstacle("cylinder", (0.06, 0.2), (0.3, 0.35, 0.4), (0.70711, 0.70711, 0.0, 0.0)),
    ij.Obstacle("sphere", (0.12,), (0.2, -0.4, 0.6)),
]


def _robots():
    yield "panda", ij.panda_source()
    yield "ur5e", ij.robot.source.ur5e_source()
    if (SHARED / "data" / "panda_mbm").exists():
        yield "mbm", ij.robot.source.mbm_panda(SHARED / "data/panda_mbm/panda_spherized.urdf")


def _states(checker: SphereValidity, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = checker.mj.jnt_range[: checker.mj.nq].T
    return np.random.default_rng(seed).uniform(lo, hi, (n, checker.mj.nq))


@pytest.mark.parametrize("name", ["panda", "ur5e", "mbm"])
def test_sphere_centres_match_mujoco_kinematics(name):
    robots = dict(_robots())
    if name not in robots:
        pytest.skip(f"needs the project's shared data at {SHARED / 'data'}")
    checker = SphereValidity(robots[name], MIXED)
    fast = checker.native
    assert fast is not None and sorted(fast.spheres) == sorted(checker.spheres)
    for q in _states(checker, 50):
        checker.data.qpos[:] = q
        mujoco.mj_kinematics(checker.mj, checker.data)
        want = checker.data.geom_xpos[fast.spheres]
        np.testing.assert_allclose(fast.sphere_centres(q), want, atol=1e-12)


def test_clearance_matches_numpy_and_validity_matches_mujoco():
    margin = 0.01
    checker = SphereValidity(ij.panda_source(), MIXED, margin)
    fast = checker.native
    assert fast is not None
    qs = _states(checker, 2000, seed=1)
    centres = np.stack([checker.sphere_centres(q).copy() for q in qs])
    d = primitive_distance(checker.shape, checker.size, checker.pos, checker.rot,
                           centres.reshape(-1, 3))  # fmt: skip
    radius = checker.mj.geom_size[checker.spheres, 0]
    want = (d.reshape(len(qs), -1, len(MIXED)) - radius[None, :, None]).min(axis=(1, 2))
    np.testing.assert_allclose(fast.clearance_batch(qs), want, atol=1e-12)
    np.testing.assert_allclose([checker.clearance(q) for q in qs[:20]], want[:20], atol=1e-12)
    valid = fast.valid_batch(qs)
    np.testing.assert_array_equal(valid, want > margin)  # the culls drop nothing
    assert [checker.valid(q) for q in qs[:50]] == list(valid[:50])
    mj_valid = np.array([checker.valid_mujoco(q) for q in qs])
    decided = np.abs(want - margin) > 1e-3  # MuJoCo's box/cylinder tests: exact to ~0.1 mm
    np.testing.assert_array_equal(mj_valid[decided], valid[decided])
    assert 0.1 < valid.mean() < 0.9  # both outcomes, often
    assert checker.checks >= 2000 + 20 + 2000 + 50


def test_motion_check_matches_ompl_segments_and_a_state_loop():
    from ompl import base as ob

    checker = SphereValidity(ij.panda_source(), MIXED, 0.005)
    fast = checker.native
    assert fast is not None
    lo, hi = checker.mj.jnt_range[:7].T
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    space.setLongestValidSegmentFraction(RESOLUTION)
    space.setup()
    extent = float(np.linalg.norm(hi - lo))
    segment = RESOLUTION * extent
    fast.set_segment(segment, native.max_segments(extent, segment))
    rng = np.random.default_rng(2)
    a_state, b_state = space.allocState(), space.allocState()
    outcomes = set()
    for _ in range(300):
        a = rng.uniform(lo, hi)
        while not fast.valid(a):
            a = rng.uniform(lo, hi)
        b = np.clip(a + rng.normal(0, 0.4, 7), lo, hi)
        for i in range(7):
            a_state[i], b_state[i] = float(a[i]), float(b[i])
        nd = space.validSegmentCount(a_state, b_state)
        assert fast.segments(a, b) == nd
        states = [a + (b - a) * (k / nd) for k in range(1, nd + 1)]
        want = all(fast.valid(q) for q in states)
        before = fast.checks
        got = fast.motion_values(list(a), list(b))
        assert got == want
        if want:  # a valid motion checks each of its nd states once
            assert fast.checks - before == nd
        outcomes.add(got)
    assert outcomes == {True, False}


def test_plans_with_the_compiled_checker_are_valid_at_dense_states():
    sc = ij.load_scenario("static2")  # its 4 cm wall
    judge = SphereValidity(sc.robot, sc.obstacles, 0.0)
    q0, q1 = tuple(sc.q_start), tuple(sc.q_goal)
    for planner in ("rrtconnect", "prm"):
        res = plan(PlanRequest(sc.robot, tuple(sc.obstacles), q0, q1, planner, 2.0))
        assert res.solved and res.checks > 100
        # checked states keep the 5 mm margin; between two of them (0.026 rad apart) a small
        # sphere can graze a corner by a fraction of a millimetre (seen: 0.16 mm once in 80
        # plans), where passing through the 4 cm wall would take centimetres
        for a, b in zip(res.path[:-1], res.path[1:], strict=True):
            for t in np.linspace(0.0, 1.0, 30):
                assert judge.clearance(a + (b - a) * t) > -0.002


def test_without_the_library_validity_goes_through_mujoco(monkeypatch):
    monkeypatch.setattr(native, "_LIB", [None])
    sc = ij.load_scenario("static1-compact")
    checker = SphereValidity(sc.robot, sc.obstacles, 0.005)
    assert checker.native is None
    assert checker.valid(sc.q_start) and checker.checks == 1
    res = plan(PlanRequest(sc.robot, tuple(sc.obstacles), tuple(sc.q_start),
                           tuple(sc.q_goal), "rrtconnect", 2.0))  # fmt: skip
    assert res.solved


@needs_shared
def test_mbm_problem_validity_matches_mujoco():
    from icf_jax.bench.suite import _mbm_scenario
    from icf_jax.world.mbm import default_mbm_urdf

    root = SHARED / "data" / "mbm" / "problems"
    sc = _mbm_scenario(str(root), "table_pick_panda/scene0001", str(default_mbm_urdf(root)))
    checker = SphereValidity(sc.robot, sc.obstacles, 0.005)
    qs = np.linspace(sc.q_start, sc.q_goal, 400)
    qs = np.concatenate([qs, _states(checker, 600, seed=3)[:, :7]])
    valid = checker.native.valid_batch(qs)
    clear = checker.native.clearance_batch(qs)
    mj_valid = np.array([checker.valid_mujoco(q) for q in qs])
    decided = np.abs(clear - 0.005) > 1e-3
    np.testing.assert_array_equal(mj_valid[decided], valid[decided])
    assert 0 < valid.sum() < len(valid)
