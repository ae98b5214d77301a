"""The agent pool's rules, the CFP planner, and the lockstep and real-time loops."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import icf_jax as ij
from icf_jax.agents.batch import predict
from icf_jax.agents.cost import (
    default_cost_weights,
    empty_stats,
    merge_stats,
    stats_cost,
    trace_stats,
    trajectory_cost,
)
from icf_jax.agents.pool import Agent, AgentPool, Evaluation, PoolConfig, switch_fallback
from icf_jax.agents.rollout import initial_state
from icf_jax.control import damped_inverse, make_params, nullspace_manipulability
from icf_jax.planners.cfp import CFPPlanner
from icf_jax.planners.planner import Decision, FixedPlanner
from icf_jax.planners.registry import make_planner
from icf_jax.robot.kinematics import forward_kinematics, jacobians
from icf_jax.sim.simulate import simulate
from icf_jax.world.scene import build_world

SMALL = PoolConfig(capacity=8, horizon=16, agent_dt=0.05, period=0.1)


@pytest.fixture(scope="module")
def static1():
    sc = ij.load_scenario("static1-compact")
    return sc, build_world(sc)


def _agent(world, value: float, label: str) -> Agent:
    p = make_params(world.model, world.obstacles.capacity, "cf-fixed")
    return Agent(p.replace(field=jnp.full_like(p.field, value)), label)


def _evaluation(cost, t=0.0, horizon=16, ee=None):
    n = len(cost)
    return Evaluation(
        t=t,
        active=np.isfinite(cost),
        cost=np.asarray(cost, float),
        terms={},
        min_clearance=np.ones(n),
        goal_distance=np.ones(n),
        offset=np.zeros(n),
        ee_pos=np.zeros((n, horizon + 1, 3)) if ee is None else ee,
        cp_pos=np.zeros((n, horizon + 1, 4, 3)),
        cp_distance=np.ones((n, horizon + 1, 5, 1)),
    )


def test_selection_hysteresis_admission_and_deviation(static1):
    _, world = static1
    pool = AgentPool(world, dataclasses.replace(SMALL, capacity=4))
    for i, v in enumerate((1.0, -1.0, 0.5, 0.0)):
        assert pool.add(_agent(world, v, f"a{i}")) == i
    # the same field vectors again: refused as a duplicate
    assert pool.add(_agent(world, 0.05, "dup")) is None
    # first selection: the cheapest; then switch only below 0.9 x the current best's cost
    assert pool.select(_evaluation([10.0, 5.0, 7.0, 9.0])) == 1
    assert pool.select(_evaluation([10.0, 5.0, 4.6, 9.0])) == 1  # 4.6 > 0.9 * 5
    assert pool.select(_evaluation([10.0, 5.0, 4.4, 9.0])) == 2  # 4.4 < 4.5
    assert pool.switches == 2
    # a full pool admits a new agent only in place of one worse than its parent
    pool.last = _evaluation([10.0, 5.0, 4.4, 9.0])
    assert pool.add(Agent(_agent(world, 0.25, "c").params, "c", parent_cost=8.0)) is None
    pool.fresh.clear()  # as after an evaluation: the four agents have costs now
    assert pool.add(Agent(_agent(world, 0.25, "c").params, "c", parent_cost=12.0)) is None
    assert pool.add(Agent(_agent(world, 0.25, "c").params, "c", parent_cost=8.0)) == 0
    assert pool.last.cost[0] == np.inf  # not evaluated yet: cannot be selected
    # a second admission of the round replaces the next worse agent, not the newcomer
    assert pool.add(Agent(_agent(world, -0.25, "d").params, "d", parent_cost=8.0)) == 3
    assert pool.slots[0] is not None and pool.slots[0].label == "c"
    # deviation: agents whose last prediction is > 5 cm from the real end effector now go
    q = np.asarray(ij.PANDA_HOME)
    ee = np.asarray(forward_kinematics(world.model, jnp.asarray(q, world.model.dtype)).ee_pos)
    traj = np.broadcast_to(ee, (4, 17, 3)).copy()
    traj[1] += [0.0, 0.2, 0.0]  # slot 1 went elsewhere
    traj[3] += [0.0, 0.2, 0.0]  # so did slot 3...
    pool.best = 3  # ...but it is the best, which is kept
    pool.last = _evaluation([1.0, 2.0, 3.0, 4.0], ee=traj)
    assert pool.prune(q, 0.1) == [1]
    assert pool.slots[1] is None and pool.slots[3] is not None


def test_slot_table_follows_every_change_of_the_slots(static1):
    """The stacked slot parameters (batch inputs, duplicate check) against the slots' agents
    themselves, through admissions, replacements, removals, a cleared pool and a slot set by
    hand; the duplicate check against a brute-force comparison with every agent that stays."""
    _, world = static1
    rng = np.random.default_rng(3)
    pool = AgentPool(world, dataclasses.replace(SMALL, capacity=5))
    base = make_params(world.model, world.obstacles.capacity, "cf-fixed")

    def random_agent(label):
        field = rng.choice([0.0, 0.5, 1.0], size=base.field.shape) + rng.normal(0, 0.05)
        params = base.replace(field=jnp.asarray(field, base.field.dtype))
        if rng.random() < 0.3:
            params = params.replace(k_cf=jnp.asarray(rng.choice([1.0, 2.0]), base.k_cf.dtype))
        return Agent(params, label, parent_cost=float(rng.uniform(0, 20)))

    def brute_duplicate(params, leaving):
        for i, a in enumerate(pool.slots):
            if a is None or i == leaving:
                continue
            close = np.max(np.abs(np.asarray(a.params.field) - params.field)) < SMALL.duplicate
            same = all(
                np.array_equal(np.asarray(x), np.asarray(y))
                for x, y in zip(
                    jax.tree.leaves(a.params.replace(field=None)),
                    jax.tree.leaves(params.replace(field=None)),
                    strict=True,
                )
            )
            if close and same:
                return True
        return False

    for step in range(120):
        action = rng.integers(6)
        occupied = [i for i, a in enumerate(pool.slots) if a is not None]
        if action <= 2:
            agent = random_agent(f"a{step}")
            leaving = int(rng.integers(5)) if occupied and rng.random() < 0.5 else None
            assert pool._is_duplicate(agent.params, leaving) == brute_duplicate(
                agent.params, leaving
            )
            pool.add(agent)
            pool.last = _evaluation(rng.uniform(0, 20, 5))
            pool.fresh.clear()
        elif action == 3 and occupied:
            pool.replace(int(rng.choice(occupied)), random_agent(f"r{step}"))
        elif action == 4 and occupied:
            pool.remove(int(rng.choice(occupied)))
        elif action == 5:
            if rng.random() < 0.1:
                pool.clear()
            else:  # by hand
                pool.slots[int(rng.integers(5))] = random_agent(f"h{step}")
        if any(a is not None for a in pool.slots):
            pool._table.sync(pool.slots)
            stacked = pool._table.params()
            for i, a in enumerate(pool.slots):
                if a is None:
                    continue
                row = jax.tree.map(lambda x, i=i: x[i], stacked)
                for x, y in zip(jax.tree.leaves(row), jax.tree.leaves(a.params), strict=True):
                    np.testing.assert_array_equal(x, np.asarray(y))


def test_pool_config_rejects_bad_values():
    with pytest.raises(ValueError, match="capacity"):
        PoolConfig(capacity=0)
    with pytest.raises(ValueError, match="hysteresis"):
        PoolConfig(hysteresis=1.5)
    with pytest.raises(ValueError, match="agent_dt"):
        PoolConfig(agent_dt=float("nan"))


@pytest.mark.slow
def test_nullspace_term_keeps_end_effector_and_raises_manipulability(static1):
    _, world = static1
    model = ij.panda(dtype=jnp.float64)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = jnp.asarray(rng.uniform(model.q_lower * 0.8, model.q_upper * 0.8))
        jac = jacobians(model, forward_kinematics(model, q)).ee
        inverse = damped_inverse(jac, jnp.float64(0.1), jnp.float64(0.01))
        qdd = nullspace_manipulability(model, forward_kinematics(model, q), jac, inverse)
        assert float(jnp.linalg.norm(jac @ qdd)) < 1e-6 * max(1.0, float(jnp.linalg.norm(qdd)))

        def m2(q):
            j = jacobians(model, forward_kinematics(model, q)).ee
            return float(jnp.linalg.det(j @ j.T))

        eps = 1e-4 / max(float(jnp.linalg.norm(qdd)), 1e-12)
        assert m2(q + eps * qdd) >= m2(q)  # moving along the term does not lower manipulability


def _short(sc, seconds):
    return dataclasses.replace(sc, time_limit=seconds)


@pytest.mark.slow
def test_lockstep_is_deterministic_and_fallback_is_recorded(static1):
    sc, world = static1
    runs = []
    for _ in range(2):
        planner = CFPPlanner(world, config=SMALL, seed=7)
        runs.append(simulate(_short(sc, 1.0), planner=planner, world=world))
    a, b = runs
    assert a.mode == "lockstep" and a.deadline_misses is None
    assert a.steps == b.steps == 100
    np.testing.assert_array_equal(a.q, b.q)
    assert a.planner["cycles"] == 10  # start + one per 0.1 s
    timing = ("first_cycle_ms", "cycle_ms_median", "cycle_ms_max")
    assert {k: v for k, v in a.planner.items() if k not in timing} == {
        k: v for k, v in b.planner.items() if k not in timing
    }
    # another seed changes the random agents' field vectors, and only theirs
    state = initial_state(world.model, sc.q_start)
    fields = []
    for seed in (7, 8):
        p = CFPPlanner(world, config=SMALL, seed=seed, spawn_per_cycle=0)
        p.start(state)
        fields.append({s.label: np.asarray(s.params.field) for s in p.pool.slots if s})
    assert "base:random1" in fields[0] and "manip:goal" in fields[0]
    np.testing.assert_array_equal(fields[0]["base:goal"], fields[1]["base:goal"])
    assert not np.allclose(fields[0]["base:random1"], fields[1]["base:random1"])


class _SlowPlanner(FixedPlanner):
    """A planner whose every update takes 0.3 s of wall time (a stand-in for a big batch)."""

    period = 0.1

    def __init__(self, name, params):
        super().__init__(name, params)
        self.updates = 0

    def update(self, state):
        time.sleep(0.3)
        self.updates += 1
        return Decision(self.params)


@pytest.mark.slow
def test_realtime_loop_never_waits_for_the_planner(static1):
    sc, world = static1
    params = make_planner("cf", world, sc).params  # type: ignore[attr-defined]
    planner = _SlowPlanner("slow", params)
    start = time.perf_counter()
    res = simulate(_short(sc, 1.0), planner=planner, world=world, mode="realtime")
    wall = time.perf_counter() - start
    assert res.mode == "realtime"
    assert res.steps == 100  # the control loop ran all its periods...
    # ...while the planner delivered only the few decisions its 0.3 s each allow in that wall
    # time (about 4 in 1.2 s; more only when a starved VM stretches the loop's wall time)
    assert planner.updates <= min(10, wall / 0.3 + 1)
    assert isinstance(res.deadline_misses, int) and 0 <= res.deadline_misses <= res.steps
    assert res.summary()["deadline_misses"] == res.deadline_misses
    # the same reactive method in lockstep reaches the same state after 1 s (no decision
    # changes its parameters), so the real-time loop integrated the same steps
    lock = simulate(_short(sc, 1.0), planner=FixedPlanner("cf", params), world=world)
    assert_close(res.q[-1], lock.q[-1], 1e-5)


@pytest.mark.slow
def test_realtime_cfp_runs_and_counts_misses(static1):
    sc, world = static1
    res = simulate(
        _short(sc, 1.0), planner=CFPPlanner(world, config=SMALL), world=world, mode="realtime"
    )
    assert res.steps == 100 and res.planner["cycles"] >= 2
    assert 0 <= res.deadline_misses <= res.steps  # type: ignore[operator]


@pytest.mark.slow
def test_cfp_reaches_the_goal_in_static1(static1):
    sc, world = static1
    res = simulate(sc, planner=CFPPlanner(world), world=world)
    assert res.success, res.summary()
    assert res.min_clearance > 0
    assert res.planner["agents_created"] >= 7


def test_unknown_loop_mode_is_rejected(static1):
    sc, world = static1
    with pytest.raises(ValueError, match="loop mode 'fast'"):
        simulate(sc, "cf", world=world, mode="fast")
    with pytest.raises(ValueError, match="unknown heuristics"):
        CFPPlanner(world, heuristics=("nearest",))
    with pytest.raises(ValueError, match="unknown method 'cfx'"):
        make_planner("cfx", world, sc)


def test_batched_agents_use_one_compilation_for_new_pools(static1):
    sc, world = static1
    from icf_jax.agents import pool as pool_module

    state = initial_state(world.model, sc.q_start)
    p1 = CFPPlanner(world, config=SMALL, seed=1)
    p1.start(state)
    before = pool_module._evaluate._cache_size()
    p2 = CFPPlanner(world, config=SMALL, seed=2)
    p2.start(state.replace(t=jnp.asarray(0.5, state.t.dtype)))
    p2.update(state)
    assert pool_module._evaluate._cache_size() == before
    jax.block_until_ready(p2.pool.best_params(0.01).field)


def test_counters_and_duplicates_on_eviction(static1):
    """Deviation deletions and admission evictions are counted apart, and a newcomer is checked
    for duplicates only against the agents that stay (not the one it replaces)."""
    _, world = static1
    pool = AgentPool(world, dataclasses.replace(SMALL, capacity=3))
    for i, v in enumerate((1.0, -1.0, 0.5)):
        assert pool.add(_agent(world, v, f"a{i}")) == i
    pool.last = _evaluation([1.0, 2.0, 9.0])
    pool.best = 0
    pool.fresh.clear()
    # a near copy of the worst agent (slot 2, which it replaces) from a better parent: admitted
    near = _agent(world, 0.45, "near")
    assert pool.add(Agent(near.params, "near", parent_cost=3.0)) == 2
    # a near copy of an agent that stays is refused
    assert pool.add(Agent(_agent(world, 0.95, "dup").params, "dup", parent_cost=0.5)) is None
    assert (pool.evicted, pool.deleted, pool.created) == (1, 0, 4)
    pool.remove(1)
    assert (pool.evicted, pool.deleted) == (1, 1)


def test_pinned_agents_are_neither_evicted_nor_pruned(static1):
    """A pinned agent (a plan follower) stays through admissions that would evict it and
    through a deviation that would delete it; an unpinned one in its place goes."""
    _, world = static1
    q = np.asarray(ij.PANDA_HOME)
    ee = np.asarray(forward_kinematics(world.model, jnp.asarray(q, world.model.dtype)).ee_pos)
    for pinned, kept in ((True, True), (False, False)):
        pool = AgentPool(world, dataclasses.replace(SMALL, capacity=2))
        assert pool.add(_agent(world, 1.0, "best")) == 0
        worst = _agent(world, -1.0, "worst")
        assert pool.add(dataclasses.replace(worst, pinned=pinned)) == 1
        pool.last, pool.best = _evaluation([1.0, 9.0]), 0
        pool.fresh.clear()
        newcomer = Agent(_agent(world, 0.3, "new").params, "new", parent_cost=2.0)
        assert (pool.add(newcomer) is None) == kept  # slot 1 is the only one it could take
        pool = AgentPool(world, dataclasses.replace(SMALL, capacity=2))
        pool.add(_agent(world, 1.0, "best"))
        pool.add(dataclasses.replace(worst, pinned=pinned))
        traj = np.broadcast_to(ee, (2, 17, 3)).copy()
        traj[1] += [0.0, 0.2, 0.0]  # slot 1 went elsewhere
        pool.best = 0
        pool.last = _evaluation([1.0, 2.0], ee=traj)
        assert pool.prune(q, 0.1) == ([] if kept else [1])


def test_selection_among_allowed_slots(static1):
    """``select(allowed=...)`` picks the cheapest allowed agent and leaves a current best that
    is not allowed, whatever the hysteresis."""
    _, world = static1
    pool = AgentPool(world, dataclasses.replace(SMALL, capacity=3))
    for i, v in enumerate((1.0, -1.0, 0.5)):
        pool.add(_agent(world, v, f"a{i}"))
    assert pool.select(_evaluation([1.0, 5.0, 9.0])) == 0
    assert pool.select(_evaluation([1.0, 5.0, 9.0]), allowed=[1, 2]) == 1
    assert pool.select(_evaluation([1.0, 5.0, 4.6]), allowed=[1, 2]) == 1  # hysteresis holds
    assert pool.select(_evaluation([1.0, 5.0, 4.4]), allowed=[1, 2]) == 2


def test_icf_commits_to_the_plan_after_a_stall(static1):
    """ICF selects only collision-free plan followers once the end effector has come less than
    COMMIT_PROGRESS closer to the goal in COMMIT_WINDOW s, not before."""
    from icf_jax.agents.rollout import initial_state
    from icf_jax.planners.icf import COMMIT_WINDOW, ICFPlanner

    sc, world = static1
    planner = ICFPlanner(world, sc, "rrtconnect", config=dataclasses.replace(SMALL, capacity=3))
    pool = planner.pool
    pool.add(_agent(world, 1.0, "greedy"))
    pool.add(dataclasses.replace(_agent(world, -1.0, "follower"), pinned=True))
    pool.add(dataclasses.replace(_agent(world, 0.5, "colliding follower"), pinned=True))
    ev = _evaluation([1.0, 5.0, 2.0])
    ev.min_clearance[2] = -0.01  # its prediction collides
    moving = initial_state(world.model, sc.q_start)
    got = []
    for k in range(int(round(COMMIT_WINDOW / 0.1)) + 2):  # the robot stands still
        state = moving.replace(t=jnp.asarray(0.1 * k, moving.t.dtype))
        got.append(planner._committed(state, ev))
    assert got[:-2] == [None] * (len(got) - 2) and got[-1] == [1]
    assert planner.committed_at is not None and abs(planner.committed_at - COMMIT_WINDOW) < 0.11


def test_cost_of_a_trace_equals_the_merged_cost_of_its_chunks(static1):
    """Continued predictions are costed chunk by chunk (cost.merge_stats): the merged stats of
    two chunks give the cost of the whole trace, with or without a collision in either."""
    sc, world = static1
    params = make_params(world.model, world.obstacles.capacity, "cf-fixed", dt=0.05)
    _, trace = predict(params, initial_state(world.model, sc.q_start), world, 2 * SMALL.horizon)
    w = default_cost_weights(world.model.dtype)
    h = SMALL.horizon
    for hit in (None, 5, h, h + 3):  # no collision; in the first chunk; at the seam; second
        tr = trace
        if hit is not None:
            tr = trace.replace(clearance=trace.clearance.at[hit:].set(-0.01))
        first = jax.tree.map(lambda x: x[: h + 1], tr)
        second = jax.tree.map(lambda x: x[h:], tr)
        merged = merge_stats(trace_stats(first, world, w), trace_stats(second, world, w, True))
        whole = trajectory_cost(tr, world, w)
        for name in ("total", "path", "safety", "joint_limits", "manipulability", "collision"):
            got, want = getattr(stats_cost(merged, w), name), getattr(whole, name)
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6, err_msg=f"{name} {hit}")
        assert_close(merge_stats(empty_stats(world.model.dtype), merged).samples, merged.samples, 0)


def test_continued_predictions_go_on_where_they_ended(static1):
    """PoolConfig.continued (the paper's chunks of n_ps steps): the second cycle's chunk starts
    where the first ended, the stored prediction is the one long rollout, and its cost is that
    rollout's with the path already behind the real robot left out."""
    sc, world = static1
    cfg = dataclasses.replace(SMALL, continued=True)
    pool = AgentPool(world, cfg)
    dt = jnp.asarray(cfg.agent_dt, world.model.dtype)
    for v in (0.0, 1.0):
        a = _agent(world, v, f"a{v}")
        pool.add(Agent(a.params.replace(dt=dt), a.label))
    state = initial_state(world.model, sc.q_start)
    ev1 = pool.evaluate(state)
    ev2 = pool.evaluate(state.replace(t=jnp.asarray(cfg.period, state.t.dtype)))
    h, behind = cfg.horizon, round(cfg.period / cfg.agent_dt)
    np.testing.assert_allclose(ev2.offset[:2], h * cfg.agent_dt - cfg.period, atol=1e-12)
    w = pool.weights
    for i in range(2):
        # the same state's end effector from two compiled kinematics (the loop's and the final
        # state's): equal up to float32 rounding (one ulp, 3e-8 m, on an AVX-512 CPU)
        assert_close(ev2.ee_pos[i, 0], ev1.ee_pos[i, -1], 1e-6)
        agent = pool.slots[i]
        _, long = predict(agent.params, state, world, 2 * h)
        assert agent.prediction.steps == 2 * h and not agent.prediction.done
        assert_close(agent.prediction.ee, long.ee_pos, 1e-6)
        done = np.sum(
            np.linalg.norm(np.diff(np.asarray(long.ee_pos)[: behind + 1], axis=0), axis=-1)
        )
        expected = float(trajectory_cost(long, world, w).total) - float(w.k_path) * done
        np.testing.assert_allclose(ev2.cost[i], expected, rtol=1e-5)
    # deviation deletes any agent where predictions continue, the best one included
    pool.best = 1
    moved = np.asarray(sc.q_start) + 0.3
    assert sorted(pool.prune(moved, cfg.period)) == [0, 1]
    assert not pool.active.any()


def test_paper_fallback_rule_ends_only_on_a_trajectory_to_the_goal(static1):
    """Section 4.4: the fallback goes off when an agent's prediction reaches the goal, not
    when one merely gets closer (this library's default rule)."""
    ev = _evaluation([1.0, 2.0])
    ev.goal_distance[:] = [0.3, 0.5]  # both collision-free, 0.3 m and 0.5 m from the goal
    ours, paper = SMALL, dataclasses.replace(SMALL, fallback_progress=False)
    assert switch_fallback(True, ev, 0.4, ours) is False  # 0.1 m closer: off
    assert switch_fallback(True, ev, 0.4, paper) is True
    ev.goal_distance[1] = 0.01
    assert switch_fallback(True, ev, 0.4, paper) is False
    ev.min_clearance[:] = -0.01  # every prediction collides: on, in both
    assert switch_fallback(False, ev, 0.4, ours) is True
    assert switch_fallback(False, ev, 0.4, paper) is True


TREE_ARM = """<mujoco><worldbody>
<body name="b1"><joint type="hinge" axis="0 0 1"/><geom type="sphere" size="0.05"/>
 <body name="side" pos="0 0.2 0"><joint type="hinge" axis="1 0 0"/><geom type="sphere" size="0.03"/>
 </body>
 <body name="b2" pos="0.1 0 0.2"><joint type="slide" axis="1 1 0"/><geom type="sphere" size="0.05"/>
  <body name="b3" pos="0 0.2 0" euler="0.3 0 0">
   <joint type="hinge" axis="0 1 0" pos="0.05 0 0" ref="0.4"/><geom type="sphere" size="0.05"/>
   <body name="b4" pos="0.3 0 0"><joint type="hinge" axis="1 0.2 0"/>
    <geom type="sphere" size="0.04"/><site name="ee" pos="0 0.05 0.1"/>
   </body>
  </body>
 </body>
</body></worldbody></mujoco>"""


@pytest.mark.parametrize("robot", ["panda", "ur5e", "tree"])
def test_manipulability_gradient_matches_autodiff(robot):
    """The closed-form kinematic Hessian and the pseudo-inverse's factorisation give
    d det(J J^T + c I)/dq (c the damping, held fixed) as autodiff through the kinematics does:
    hinges, a slide, a joint off the end effector's chain, poses near singular ones (damped)
    and away from them, where it is the gradient of det(J J^T)."""
    import mujoco

    from icf_jax.control import _gram_det, manipulability_gradient

    if robot == "tree":
        mj = mujoco.MjModel.from_xml_string(TREE_ARM)
        model = ij.RobotModel.from_mjmodel(mj, velocity_limits=[1.0] * 5, dtype=jnp.float64)
    else:
        model = ij.robot_source(robot).model(dtype=jnp.float64)
    lambda_0, m_0 = jnp.float64(0.1), jnp.float64(0.01)
    EYE6 = jnp.eye(6, dtype=jnp.float64)  # noqa: N806

    def jac_at(q):
        return jacobians(model, forward_kinematics(model, q)).ee

    def damping(j):  # damped_inverse's rule
        m2 = jnp.maximum(_gram_det(j @ j.T), 0.0)
        return jnp.where(m2 < m_0**2, lambda_0**2 * (1 - m2 / m_0**2), 0.0) + 1e-9

    rng = np.random.default_rng(0)
    lo = np.maximum(np.asarray(model.q_lower), -2.5)
    hi = np.minimum(np.asarray(model.q_upper), 2.5)
    damped = undamped = 0
    poses = [rng.uniform(lo, hi) for _ in range(8)] + [np.zeros(model.num_joints)]  # zero: singular
    for q in map(jnp.asarray, poses):
        kin = forward_kinematics(model, q)
        jac = jacobians(model, kin).ee
        got = manipulability_gradient(model, kin, jac, damped_inverse(jac, lambda_0, m_0))
        c = damping(jac)
        want = jax.grad(lambda q, c=c: jnp.linalg.det(jac_at(q) @ jac_at(q).T + c * EYE6))(q)
        scale = max(float(jnp.max(jnp.abs(want))), 1e-12)
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), atol=1e-9 * scale)
        if float(c) < 1e-8:  # undamped: the gradient of m^2 itself
            undamped += 1
            plain = jax.grad(lambda q: jnp.linalg.det(jac_at(q) @ jac_at(q).T))(q)
            np.testing.assert_allclose(np.asarray(got), np.asarray(plain), atol=1e-5 * scale)
        else:
            damped += 1
    assert damped > 0 and (robot == "tree" or undamped > 0)
