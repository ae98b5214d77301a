"""ICF: agents from a real OMPL plan through Algorithms 1 and 2, and the global planners alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import run_icf

import icf_jax as ij
from icf_jax.agents.pool import PoolConfig
from icf_jax.agents.rollout import initial_state
from icf_jax.global_planning.timing import time_path
from icf_jax.planners.icf import ICFPlanner
from icf_jax.planners.profile import PROFILES
from icf_jax.planners.registry import make_planner
from icf_jax.sim.open_loop import simulate_global
from icf_jax.sim.simulate import simulate
from icf_jax.world.scene import build_world


@pytest.fixture(scope="module")
def static1():
    sc = ij.load_scenario("static1-compact")
    return sc, build_world(sc)


@pytest.mark.slow
def test_plan_agents_carry_the_extracted_field_vectors(static1):
    sc, world = static1
    planner = ICFPlanner(
        world, sc, "rrtconnect", config=PoolConfig(capacity=18, horizon=16), spawn_per_cycle=0
    )  # the plan's agents alone (creation on encounters: CFP's, tested there)
    try:
        planner.start(initial_state(world.model, sc.q_start))
        ex, path = planner.latest, planner.latest_path
        assert ex is not None and path is not None and planner.plans == {"solved": 1}
        agents = {a.label: a for a in planner.pool.slots if a is not None}
        heuristic = [k for k in agents if not k.startswith("plan")]
        assert heuristic == ["goal0", "goal_line1", "random2", "random3"]
        # 4 heuristic agents + 4 parameter sets x 3 field sets, less (P_best, B_best): before any
        # evaluation P_best is the goal-heuristic agent, which took the plan's posture itself;
        # and the two plan followers, whose reference starts at the plan's first configuration
        assert len(agents) == 17 and "plan1:best:B_best" not in agents
        for label in ("plan1:follow:B_A1", "plan1:follow-pure:B_A1"):
            follower = agents.pop(label).params
            assert float(follower.track) == 1.0
            np.testing.assert_allclose(follower.ref_path[0], path[0], atol=1e-5)
            assert planner.pool.slots[
                [a.label if a else None for a in planner.pool.slots].index(label)
            ].pinned
            ref = planner.references[1].samples  # the plan timed every REF_DT, to its end
            assert np.allclose(ref[-1], path[-1], atol=1e-6)
            window = np.concatenate([ref, np.repeat(ref[-1:], 32, axis=0)])[:32]
            np.testing.assert_allclose(follower.ref_path, window, atol=1e-5)
        assert float(follower.k_cf) == 0.0 and float(follower.k_rep) == 0.0  # the pure one
        assert float(follower.k_track_v) > 0.0  # velocity-level tracking
        goal_agent = agents.pop("goal0").params
        np.testing.assert_allclose(goal_agent.q_posture, path[-1], atol=1e-6)
        goal = goal_agent.field  # B_best before the first plan: the goal heuristic
        np.testing.assert_allclose(goal, planner.default_field, atol=1e-6)
        b_a1 = np.where(np.asarray(ex.valid1)[..., None], np.asarray(ex.b1), np.asarray(goal))
        b_a2 = np.where(np.asarray(ex.valid2)[..., None], np.asarray(ex.b2), b_a1)
        np.testing.assert_allclose(agents["plan1:best:B_A1"].params.field, b_a1, atol=1e-6)
        np.testing.assert_allclose(agents["plan1:best:B_A2"].params.field, b_a2, atol=1e-6)
        for label in ("posture", "manip", "weak"):
            for b in ("B_best", "B_A1", "B_A2"):
                agent = agents[f"plan1:{label}:{b}"].params
                np.testing.assert_allclose(agent.q_posture, path[-1], atol=1e-6)
                assert float(agent.k_posture) >= planner.posture_gain
        assert float(agents["plan1:manip:B_A1"].params.k_ns) == 2.0
        assert float(agents["plan1:weak:B_A1"].params.k_cf) == 0.5 * float(planner.base.k_cf)
        # field vectors are unit length wherever an algorithm gave one
        norms = np.linalg.norm(np.asarray(ex.b1)[np.asarray(ex.valid1)], axis=-1)
        np.testing.assert_allclose(norms, 1.0, atol=1e-5)
    finally:
        planner.close()


@pytest.mark.slow
def test_icf_reaches_the_goal_in_static1(static1):
    sc, world = static1
    res = simulate(sc, planner=make_planner("icf-rrtconnect", world, sc), world=world)
    assert res.success, res.summary()
    assert res.planner["plan_results"].get("solved", 0) >= 1
    assert res.planner["plan_requests"] >= 2  # re-planning every second of robot time


@pytest.mark.slow
def test_global_planners_alone(static1):
    sc, _ = static1
    res = simulate_global(sc, "rrtconnect", time_budget=2.0)
    assert res.success and res.mode == "open-loop", res.summary()
    assert res.planner["plan_status"] == "solved" and res.planner["checks_per_s"] > 0
    assert res.iteration_ms_median == pytest.approx(res.planner["planning_time_s"] * 1e3)
    # the open-loop execution respects the end-effector speed limit of the controllers
    speed = np.linalg.norm(np.diff(res.ee_pos, axis=0), axis=1) / 0.01
    assert speed.max() <= 0.3 * 1.05
    moving = ij.load_scenario("dynamic1-compact")
    with pytest.raises(ValueError, match="static scenes"):
        simulate_global(moving, "prm")


def test_open_loop_runs_compile_no_program_after_the_first():
    """A second open-loop run on another scene (another obstacle count and path length, the
    same cloud capacity) compiles nothing: each run once compiled ~49 programs (closures over
    its model, the path's length as a shape), and a long-lived process grew ~50 MB a run (the
    soak)."""
    import threading

    from jax import monitoring

    from icf_jax.world.generator import random_scenario

    counting = {"on": False, "n": 0}
    here = threading.get_ident()

    def count(event: str, duration_secs: float, **_) -> None:
        # this thread's compilations only: an earlier test's thread (e.g. a real-time run's
        # agent thread still finishing its first compilation) may compile meanwhile
        if counting["on"] and "backend_compile" in event and threading.get_ident() == here:
            counting["n"] += 1

    monitoring.register_event_duration_secs_listener(count)
    first_scene = random_scenario(103, dynamic_probability=0.0)
    first = simulate_global(first_scene, "rrtconnect")
    second_scene = random_scenario(106, dynamic_probability=0.0)
    assert len(second_scene.obstacles) != len(first_scene.obstacles)
    counting["on"] = True
    second = simulate_global(second_scene, "rrtconnect")
    counting["on"] = False
    assert first.success and second.success
    assert len(second.q) != len(first.q)
    assert counting["n"] == 0


def test_time_path_obeys_both_limits():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]])
    ee = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0.3, 0]])
    qs = time_path(path, ee, np.array([2.0, 2.0]), v_max=0.3, dt=0.01)
    assert np.allclose(qs[0], path[0]) and np.allclose(qs[-1], path[-1])
    # segment 1 is joint-limited (1 rad at 2 rad/s = 0.5 s), segment 2 speed-limited (1 s)
    assert len(qs) == pytest.approx(150, abs=2)
    assert np.max(np.abs(np.diff(qs, axis=0))) / 0.01 <= 2.0 + 1e-9


def test_bad_icf_settings_are_rejected(static1):
    sc, world = static1
    with pytest.raises(ValueError, match="Profile.replan must be finite and > 0 s, got 0"):
        ICFPlanner(world, sc, "prm", profile=dataclasses.replace(PROFILES["default"], replan=0))
    with pytest.raises(ValueError, match="unknown global planner 'astar'"):
        ICFPlanner(world, sc, "astar")


@pytest.mark.slow
def test_icf_run_with_a_global_planner_alone(tmp_path):
    import json

    out = tmp_path / "rrtc"
    result = run_icf(
        "run",
        "static1-compact",
        "--method",
        "rrtconnect",
        "--budget",
        "2",
        "--out",
        str(out),
        "--quiet",
    )
    assert result.returncode == 0, result.stderr
    assert "global plan" in result.stdout and "(*)" in result.stdout
    summary = json.loads((out / "result.json").read_text())
    assert summary["success"] is True and summary["mode"] == "open-loop"
    assert summary["planner"]["plan_status"] == "solved"
