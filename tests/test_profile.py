"""System profiles: the paper's system as written beside this library's (planners.profile)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import icf_jax as ij
from icf_jax.agents.pool import PoolConfig
from icf_jax.agents.rollout import initial_state
from icf_jax.bench.runs import profile_label, split_label
from icf_jax.control import control_command, make_params
from icf_jax.planners.icf import ICFPlanner
from icf_jax.planners.profile import ABLATIONS, PROFILES, Profile, profile
from icf_jax.world.cloud import cloud_at
from icf_jax.world.scene import build_world


@pytest.fixture(scope="module")
def static1():
    sc = ij.load_scenario("static1-compact")
    return sc, build_world(sc)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"plan_budget": 0.0}, "Profile.plan_budget must be finite and > 0 s, got 0.0"),
        ({"replan": float("nan")}, "Profile.replan must be finite and > 0 s, got nan"),
        ({"plan_arrival": "soon"}, "Profile.plan_arrival must be one of"),
        ({"derived": ("posture", "fast")}, r"Profile.derived: unknown sets \['fast'\]"),
    ],
)
def test_bad_profiles_are_refused_in_one_line(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(PROFILES["default"], **change)
    with pytest.raises(ValueError, match="unknown profile 'papers'; expected one of"):
        profile("papers")


def test_profile_labels_round_trip():
    assert split_label("icf-prm@paper") == ("icf-prm", "paper")
    assert split_label("cf") == ("cf", "default")
    assert profile_label("icf-prm", "paper") == "icf-prm@paper"
    assert profile_label("rrtconnect", "paper") == "rrtconnect"  # a global planner alone
    assert profile_label("apf", "default") == "apf"


def test_paper_vlc_scales_the_rotational_force_by_k_vlc(static1):
    """Eq. 1 scales all of f_vlc by k_vlc: with ``vlc_rot_scaled`` the rotational part of the
    end-effector force is k_vlc times the default's, the translational part unchanged."""
    sc, world = static1
    model = world.model
    cloud = cloud_at(world.template, world.obstacles, 0.0)
    # a pose close to static1's obstacle (so that the priority weight, hence k_vlc, is < 1) with
    # an orientation error and a speed above v_min
    q = jnp.asarray(sc.q_goal, model.dtype)
    dq = jnp.full((model.num_joints,), 0.2, model.dtype)
    rot = jnp.asarray(np.eye(3), model.dtype)
    out = {}
    for scaled in (0.0, 1.0):
        params = make_params(model, world.obstacles.capacity, "cf", vlc_rot_scaled=scaled)
        out[scaled] = control_command(
            params, model, q, dq, cloud, world.goal_pos + 0.2, rot, jnp.zeros((), model.dtype)
        )
    kv = float(out[0.0].k_vlc)
    assert 0.0 < kv < 1.0, kv
    assert float(jnp.linalg.norm(out[0.0].f_ee[3:])) > 1e-3
    np.testing.assert_allclose(out[1.0].f_ee[:3], out[0.0].f_ee[:3], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(out[1.0].f_ee[3:], kv * out[0.0].f_ee[3:], rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_paper_profile_icf_moves_before_its_first_plan_and_makes_plan_agents_only(static1):
    """The paper's ICF: no heuristic agents, no waiting for the first plan (the reactive
    controller drives the robot until it lands, its own planning time after the request), then
    only the plan's agents: 3 field-vector sets x (P_best + the manipulability and weak sets),
    without the nullspace pull toward the plan's end and without plan followers."""
    sc, world = static1
    paper = PROFILES["paper"]
    planner = ICFPlanner(world, sc, "rrtconnect", profile=paper, config=PoolConfig(capacity=12))
    dt = planner.period
    try:
        state = initial_state(world.model, sc.q_start)
        decision = planner.start(state)
        assert planner.requests == 1 and planner.pool.active.sum() == 0
        assert decision.info["best_label"] == "reactive"
        np.testing.assert_allclose(decision.params.field, planner.default_field)
        assert float(decision.params.vlc_rot_scaled) == 1.0
        assert planner.pending is not None and planner.pending.solved  # back, not landed
        response = planner.pending
        lands = planner.pending.planning_time
        t = 0.0
        while planner.latest is None:
            t += dt
            assert t < lands + dt + 1e-9, "the plan did not land after its planning time"
            decision = planner.update(state.replace(t=jnp.asarray(t, state.t.dtype)))
        assert t >= lands - 1e-9
        labels = sorted(a.label for a in planner.pool.slots if a is not None)
        assert labels == sorted(
            f"plan1:{p}:{b}" for p in ("best", "manip", "weak") for b in ("B_best", "B_A1", "B_A2")
        ), labels
        for agent in planner.pool.slots:
            if agent is not None:
                assert float(agent.params.k_posture) == 0.0 and not agent.pinned
                assert float(agent.params.track) == 0.0
        assert decision.info["best_label"].startswith("plan1:")
        # predictions continue: every plan agent's now covers one chunk from where it started
        for agent in planner.pool.slots:
            if agent is not None:
                assert agent.prediction is not None
                assert agent.prediction.steps == planner.config.horizon
        # a second plan's agents join; the first plan's keep their predictions
        kept = {id(a): a.prediction for a in planner.pool.slots if a is not None}
        planner._receive(response)
        still = [a for a in planner.pool.slots if a is not None and id(a) in kept]
        assert still and all(a.prediction is kept[id(a)] for a in still)
    finally:
        planner.close()


def test_default_profile_is_this_librarys_system():
    p = PROFILES["default"]
    assert isinstance(p, Profile) and p.first_plan_wait and p.followers and p.posture_pull
    assert (p.plan_budget, p.replan, p.first_budget) == (0.8, 1.0, 10.0)


def test_profiles_set_the_pool_rules(static1):
    """The paper's predictions continue in chunks and its fallback ends only at the goal; the
    default's restart and end on progress; an explicit pool config keeps its sizes."""
    sc, world = static1
    for name, continued in (("paper", True), ("default", False)):
        planner = ICFPlanner(world, sc, profile=PROFILES[name], config=PoolConfig(capacity=5))
        cfg = planner.config
        assert (cfg.continued, cfg.fallback_progress, cfg.capacity) == (continued, not continued, 5)


def test_ablation_profiles_each_take_one_group_from_the_paper():
    """Every field in which the default and the paper differ belongs to exactly one ablation
    group; each variant is the default with exactly its group's fields as the paper's."""
    default, paper = PROFILES["default"], PROFILES["paper"]
    fields = [f.name for f in dataclasses.fields(Profile) if f.name != "name"]
    differing = [f for f in fields if getattr(default, f) != getattr(paper, f)]
    grouped = [f for group in ABLATIONS.values() for f in group]
    assert sorted(grouped) == sorted(differing)
    for name, group in ABLATIONS.items():
        variant = PROFILES[name]
        changed = [f for f in fields if getattr(variant, f) != getattr(default, f)]
        assert changed == [f for f in fields if f in group], name
        assert all(getattr(variant, f) == getattr(paper, f) for f in group)


def test_suites_take_profile_labels():
    from icf_jax.bench.suite import _check_methods

    _check_methods(["icf-prm@no-followers", "icf-prm@paper", "cf", "rrtconnect"])
    with pytest.raises(ValueError, match=r"unknown methods \['icf-prm@nope'\]"):
        _check_methods(["icf-prm@nope"])
