"""ICF: predictive agents whose field vectors come from a global joint-space plan.

Every ``replan`` seconds of robot time the planner sends the OMPL worker a request — the current
configuration, the scenario's goal configuration and a static snapshot of the obstacles (with a
sensor: the latest frame's distance map, nothing of the primitives) — and
when the joint path comes back, Algorithms 1 and 2 turn it into field-vector sets B_A1 and B_A2
(``extract_field_vectors``; where a pair is degenerate, B_A2 falls back to B_A1 and B_A1 to the
current best agent's B_best). New agents are then (P_best, B_best), (P_best, B_A1),
(P_best, B_A2) and the same three sets with other parameter sets made from the base parameters:
a stronger nullspace pull toward the plan, the nullspace manipulability force, and a weaker
circular field. Every agent of a plan also carries the plan's last configuration (``q_posture``)
with a nullspace pull toward it of at least ``posture_gain``: beyond the paper, which passes the
plan on only as field vectors, this resolves the arm's redundancy as the plan does — without it
the arm reached the goal position in static2-compact on an IK branch where the goal orientation
needs a joint beyond its limit, and stalled there. They replace the worst agents of the pool.
Between plans the pool works as in CFP (evaluation, hysteresis, deviation deletion, fallback),
including CFP's creation of agents where a prediction meets an obstacle (heuristic field vectors
for that obstacle, at most ``spawn_per_cycle`` encounters a cycle): a plan made in a static
snapshot knows nothing of an obstacle that will fall onto the arm before the next plan (measured
in dynamic1-compact: without it 8 of 15 seeds collided at t = 1 s, in each ICF variant).

When results arrive: in lockstep mode (``blocking=True``) a plan requested at t is applied at
t + ``replan`` (waiting for the worker if it is still busy, up to its deadline), so runs do not
depend on how fast this machine plans. In real-time mode the planner polls and applies a plan as
soon as it is there. In both modes the first plan (budget ``first_budget``) is awaited before
the robot moves. A failed plan (no path, invalid start, worker crash or timeout) is counted and
the agents carry on.

All of the above is the ``default`` profile (``planners.profile``); the ``paper`` profile plans
with 0.2 s every 0.2 s, lands a lockstep plan once its own planning time has passed, lets the
robot move on the reactive controller until then, makes only the plan's agents (no heuristic,
encounter or plan-following agents, no posture pull), continues their predictions toward the
goal chunk by chunk, and switches the fallback as section 4.4 does: on when every agent was
deleted for deviating from the real robot, off on a feasible trajectory to the goal. While no
agent exists the robot drives on the last selected agent's parameters.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..agents.batch import snapshot_world
from ..agents.pool import (
    Agent,
    AgentPool,
    Evaluation,
    PoolConfig,
    pool_summary,
)
from ..agents.rollout import RobotState
from ..control import AGENT_JLA_MARGIN, DEFAULTS, REF_WAYPOINTS, ControlParams, make_params
from ..fields.heuristics import HEURISTICS
from ..global_planning.extraction import Extraction, extract_field_vectors
from ..global_planning.ompl_plan import RESOLUTION, PlanRequest, PlanResponse, obstacles_at
from ..global_planning.timing import time_path
from ..global_planning.validity import MapSnapshot
from ..global_planning.worker import PlannerWorker
from ..robot.kinematics import end_effector_position, forward_kinematics
from ..world.scenarios import Scenario
from ..world.scene import World, scene_cloud
from .cfp import EncounterSpawner, heuristic_field_sets
from .planner import Decision, Refiner, agent_decision, sense_agents
from .profile import PROFILES, Profile, pool_config, profile_params

ROOT_HEURISTICS = ("goal", "goal_line", "random", "random")
# Plan-following agents (beyond the paper, docs/planners.md): the joints follow the latest plan,
# timed at REF_SPEED [m/s] of the end effector and REF_JOINT_SPEED x the joint limits: one by a
# joint PD with the plan's field vectors B_A1 on top (base gains), one executing the plan alone
# (no fields, velocity-level tracking: the real robot does exactly what it predicted).
# (label, multiplicative factors, absolute values), as DERIVED_PARAM_SETS
FOLLOWERS: tuple[tuple[str, dict[str, float], dict[str, float]], ...] = (
    ("follow", {}, {}),
    ("follow-pure", {"k_cf": 0.0, "k_rep": 0.0}, {"k_track_v": 10.0}),
)
FOLLOWED_PLANS = 2  # the followers of this many latest plans stay in the pool
# Commitment to the plan (beyond the paper): once the end effector got less than COMMIT_PROGRESS
# [m] closer to the goal in COMMIT_WINDOW [s] of robot time (away from the goal), only plan
# followers whose prediction is collision-free are selected from then on (any agent while none
# is). A 2 s prediction cannot see that a plan's detour ends at the goal while greedier agents
# circle a local minimum: measured on MotionBenchMaker problems that stalled or timed out 4-30 cm
# from the goal (docs/planners.md).
COMMIT_WINDOW = 1.5
COMMIT_PROGRESS = 0.01
REF_DT = 0.1  # s between reference configurations
REF_SPEED = 0.8 * DEFAULTS["v_max"]
REF_JOINT_SPEED = 0.5
# CFP's creation on encounter, with CFP's heuristics (random twice), at most 2 encounters a cycle
SPAWN_HEURISTICS = tuple(h for h in HEURISTICS if h != "random") + ("random", "random")

# parameter sets derived from P_best: (label, multiplicative factors, absolute values)
# (from the base parameters; every plan also sets q_posture and at least posture_gain)
DERIVED_PARAM_SETS: tuple[tuple[str, dict[str, float], dict[str, float]], ...] = (
    ("posture", {}, {"k_posture": 16.0}),
    ("manip", {}, {"k_ns": 2.0}),
    ("weak", {"k_cf": 0.5}, {}),
)


@functools.partial(jax.jit, static_argnames="num_obstacles")
def _extract(world: World, t, path, radius, num_obstacles: int) -> Extraction:
    snap = snapshot_world(world, t)
    cloud = scene_cloud(snap, jnp.zeros((), t.dtype))
    return extract_field_vectors(world.model, cloud, path, num_obstacles, radius)


class ICFPlanner:
    """Informed circular fields with one OMPL planner (see the module docstring)."""

    def __init__(
        self,
        world: World,
        scenario: Scenario,
        global_planner: str = "prm",
        *,
        profile: Profile = PROFILES["default"],
        config: PoolConfig | None = None,
        resolution: float = RESOLUTION,
        radius: float = 0.2,
        num_states: int = 32,
        real_dt: float = 0.01,
        blocking: bool = True,
        seed: int = 0,
        posture_gain: float = 8.0,
        spawn_per_cycle: int = 2,
        overrides: dict[str, float] | None = None,
        refine: int = 0,
    ):
        if not radius > 0:
            raise ValueError(f"radius={radius} must be > 0")
        self.profile = profile
        replan, time_budget = profile.replan, profile.plan_budget
        followers = FOLLOWERS if profile.followers else ()
        derived = tuple(d for d in DERIVED_PARAM_SETS if d[0] in profile.derived)
        posture_gain = posture_gain if profile.posture_pull else 0.0
        spawn_per_cycle = spawn_per_cycle if profile.encounter_agents else 0
        self.name = f"icf-{global_planner}"
        self.world, self.scenario = world, scenario
        # 4 heuristic agents + 4 parameter sets x 3 field sets of the latest plan + the followers
        # of the latest FOLLOWED_PLANS plans
        self.followers = followers
        capacity = 16 + FOLLOWED_PLANS * len(followers)
        config = pool_config(profile, config or PoolConfig(capacity=capacity))
        self.pool = AgentPool(world, config)
        self.config = self.pool.config
        self.period = self.config.period
        self.global_planner = global_planner
        self.replan, self.time_budget, self.resolution = replan, time_budget, resolution
        self.first_budget = profile.first_budget
        self.radius, self.num_states = radius, num_states
        self.derived = derived
        self.real_dt = real_dt
        self.blocking = blocking
        self.seed = seed
        self.posture_gain = posture_gain
        self.spawner = EncounterSpawner(world, SPAWN_HEURISTICS, seed + 1, spawn_per_cycle)
        self.refiner = Refiner(refine) if refine else None
        self.base = make_params(
            world.model,
            world.obstacles.capacity,
            "cf-fixed",
            dt=self.config.agent_dt,
            **{"jla_margin": AGENT_JLA_MARGIN, **profile_params(profile), **(overrides or {})},
        )
        PlanRequest(  # validate the planner settings now, not in the worker
            scenario.robot,
            (),
            (0.0,),
            (0.0,),
            global_planner,
            time_budget,
            resolution,
            num_states,
        )
        self.worker: PlannerWorker | None = None
        self.pending: PlanResponse | None = None  # a plan back from the worker, not landed yet
        self.fallback = False
        self.last_params: ControlParams | None = None  # the last decision's
        self.plan_ms: list[float] = []
        self.requests = 0
        self.plans: dict[str, int] = {}
        self.planning_times: list[float] = []
        self.requested_at = -np.inf
        self.default_field = self.base.field
        self.latest: Extraction | None = None  # for visualisation
        self.latest_path: np.ndarray | None = None
        # the latest FOLLOWED_PLANS plans timed at REF_DT, by request number
        self.references: dict[int, _Reference] = {}
        self.progress: collections.deque[tuple[float, float]] = collections.deque()
        self.committed_at: float | None = None  # robot time of the commitment to the plan

    # -- the global planner ---------------------------------------------------------------------
    def plan_request(self, state: RobotState, budget: float | None = None) -> PlanRequest:
        """The request for a plan from ``state``: the obstacles frozen at ``state.t``, or, with
        cameras, the latest frame's distance map and no primitives."""
        sensed = self.world.distance
        return PlanRequest(
            self.scenario.robot,
            obstacles_at(self.scenario.obstacles, float(state.t)) if sensed is None else (),
            tuple(float(x) for x in np.asarray(state.q)),
            tuple(float(x) for x in self.scenario.q_goal),
            self.global_planner,
            budget or self.time_budget,
            self.resolution,
            self.num_states,
            request_id=self.requests,
            sensed=None if sensed is None else MapSnapshot.of(sensed),
        )

    def _request(self, state: RobotState, budget: float | None = None) -> None:
        assert self.worker is not None
        self.requests += 1
        self.worker.submit(self.plan_request(state, budget))
        self.requested_at = float(state.t)

    def _receive(self, response: PlanResponse | None) -> None:
        if response is None:
            return
        self.plans[response.status] = self.plans.get(response.status, 0) + 1
        if not response.solved or response.path is None:
            return
        self.planning_times.append(response.planning_time)
        dtype = self.world.model.dtype
        ex = _extract(
            self.world,
            jnp.asarray(self.requested_at, dtype),
            jnp.asarray(response.path, dtype),
            jnp.asarray(self.radius, dtype),
            self.world.obstacles.capacity,
        )
        self.latest, self.latest_path = ex, response.path
        best = self.pool.slots[self.pool.best] if self.pool.best is not None else None
        p_best = best.params if best is not None else self.base.replace(field=self.default_field)
        end = jnp.asarray(response.path[-1], p_best.q_posture.dtype)
        p_best = p_best.replace(
            q_posture=end, k_posture=jnp.maximum(p_best.k_posture, self.posture_gain)
        )
        base = self.base.replace(q_posture=end, k_posture=p_best.k_posture)
        # agents already in the pool (heuristic ones, older plans') get the new posture too:
        # without it a heuristic agent chosen near the goal stalled on the wrong IK branch (a
        # changed agent predicts anew: where predictions continue, they restart at each plan)
        for i, agent in enumerate(self.pool.slots):
            if agent is not None and self.profile.posture_pull:
                gain = jnp.maximum(agent.params.k_posture, self.posture_gain)
                self.pool.replace(
                    i,
                    dataclasses.replace(
                        agent, params=agent.params.replace(q_posture=end, k_posture=gain)
                    ),
                )
        b_best = np.asarray(p_best.field)
        b_a1 = np.where(np.asarray(ex.valid1)[..., None], np.asarray(ex.b1), b_best)
        b_a2 = np.where(np.asarray(ex.valid2)[..., None], np.asarray(ex.b2), b_a1)
        self._add_followers(base, b_a1, response.path)
        variants = [("best", p_best)] + [
            (label, _derive(base, scale, absolute)) for label, scale, absolute in self.derived
        ]
        for label, params in variants:
            for name, field in (("B_best", b_best), ("B_A1", b_a1), ("B_A2", b_a2)):
                agent = Agent(
                    params.replace(field=jnp.asarray(field, params.field.dtype)),
                    f"plan{self.requests}:{label}:{name}",
                    parent_cost=-np.inf,  # new global information replaces the worst agents
                )
                self.pool.add(agent)

    def _add_followers(self, base: ControlParams, field: np.ndarray, path: np.ndarray) -> None:
        """The latest plan's followers, beside those of the previous FOLLOWED_PLANS - 1 plans
        (the oldest plan's make way). They are pinned (no deletion for deviation, no eviction):
        re-anchored at the real state every cycle, they are each plan's standing offer, which
        the cost accepts or not. Measured on the MotionBenchMaker shelves: unpinned, the
        encounter-made children of greedier agents evicted them in the first cycle and they
        never drove the robot; with only the latest plan's, a new plan made near the goal (a
        detour, as RRTConnect's often are) replaced the one about to arrive."""
        if not self.followers:
            return
        plan = self.requests
        self.references[plan] = _Reference(self.world.model, path)
        for old in sorted(self.references)[:-FOLLOWED_PLANS]:
            del self.references[old]
        retire = [
            i
            for i, a in enumerate(self.pool.slots)
            if a is not None and a.pinned and a.plan not in self.references
        ]
        for label, scale, absolute in self.followers:
            params = _derive(base, scale, absolute).replace(
                field=jnp.asarray(field, base.field.dtype),
                track=jnp.ones((), base.dt.dtype),
                ref_dt=jnp.asarray(REF_DT, base.dt.dtype),
                ref_path=self.references[plan].anchored(np.asarray(path[0])),
            )
            agent = Agent(params, f"plan{plan}:{label}:B_A1", -np.inf, pinned=True, plan=plan)
            if retire:  # in the slot of a retired follower
                self.pool.replace(retire.pop(0), agent)
            else:
                self.pool.add(agent)
        for i in retire:
            self.pool.remove(i)

    def _follow_from(self, state: RobotState) -> None:
        """Re-anchor every plan-following agent's reference at the real state (each cycle):
        its own plan's, or the latest plan's once its own is no longer kept."""
        if not self.references:
            return
        latest = max(self.references)
        paths: dict[int, np.ndarray] = {}
        for i, agent in enumerate(self.pool.slots):
            if agent is None or float(agent.params.track) <= 0.5:
                continue
            plan = agent.plan if agent.plan in self.references else latest
            if plan not in paths:
                paths[plan] = self.references[plan].anchored(np.asarray(state.q))
            params = agent.params.replace(ref_path=paths[plan])
            self.pool.replace(i, dataclasses.replace(agent, params=params, plan=plan))

    def _plan_step(self, state: RobotState) -> None:
        assert self.worker is not None
        t = float(state.t)
        due = t >= self.requested_at + self.replan - 1e-9
        if self.blocking and self.profile.plan_arrival == "planning_time":
            # a plan lands once its own planning time has passed in robot time (the worker is
            # waited for: robot time stands still meanwhile, as in lockstep)
            if self.pending is None and self.worker.busy:
                self.pending = self.worker.wait()
            if self.pending is not None:
                lands = self.requested_at + (self.pending.planning_time or 0.0)
                if t < lands - 1e-9:
                    return
                self._receive(self.pending)
                self.pending = None
            if due:
                self._request(state)
        elif self.blocking:
            if not due:
                return
            if self.worker.busy:
                self._receive(self.worker.wait())
            self._request(state)
        else:
            self._receive(self.worker.poll())
            if due and not self.worker.busy:
                self._request(state)

    def _committed(self, state: RobotState, ev: Evaluation) -> list[int] | None:
        """The slots selection is restricted to: the collision-free plan followers once the
        robot has stalled away from the goal (COMMIT_WINDOW, COMMIT_PROGRESS), else None."""
        t = float(state.t)
        ee = np.asarray(end_effector_position(self.world.model, state.q))
        now = float(np.linalg.norm(ee - np.asarray(self.world.goal_pos)))
        self.progress.append((t, now))
        slack = self.period / 2  # cycle times carry float error
        while len(self.progress) > 1 and self.progress[1][0] <= t - COMMIT_WINDOW + slack:
            self.progress.popleft()
        if self.committed_at is None and self.followers and now > self.config.goal_tolerance:
            t0, then = self.progress[0]
            if t - t0 >= COMMIT_WINDOW - slack and then - now < COMMIT_PROGRESS:
                self.committed_at = t
        if self.committed_at is None:
            return None
        safe = [
            i
            for i, a in enumerate(self.pool.slots)
            if a is not None and a.pinned and np.isfinite(ev.cost[i]) and ev.min_clearance[i] > 0.0
        ]
        return safe or None

    # -- the planner interface ------------------------------------------------------------------
    def start(self, state: RobotState) -> Decision:
        if self.worker is None:
            self.worker = PlannerWorker(seed=self.seed)
        self.pool.clear()
        self.last_params = None
        self.progress.clear()
        self.committed_at = None
        # heuristic agents (as CFP's first ones) stay in the pool next to the plans' agents: the
        # robot has agents before the first plan arrives and when plans fail (measured: without
        # them static2-compact collided whenever no plan came, and in 1 of 3 PRM seeds whose field
        # sets all collided)
        kin = forward_kinematics(self.world.model, state.q)
        self.spawner.start_pos = kin.ee_pos
        points = jnp.concatenate([kin.ee_pos[None], kin.cp_pos])
        sets = heuristic_field_sets(
            self.world,
            state.t,
            jnp.zeros_like(state.t),
            points,
            jnp.zeros_like(points),
            kin.ee_pos,
            jax.random.PRNGKey(self.seed),
            ROOT_HEURISTICS,
            -1,  # the seed's key itself (passed, not defaulted: one compilation with the spawner's)
        )
        self.default_field = sets[0]  # B_best before any agent was evaluated: goal heuristic
        if self.profile.heuristic_agents:
            for i, (name, field) in enumerate(zip(ROOT_HEURISTICS, sets, strict=True)):
                self.pool.add(Agent(self.base.replace(field=field), f"{name}{i}"))
        self._request(state, self.first_budget)
        if self.profile.first_plan_wait:
            self._receive(self.worker.wait())  # the first plan is awaited in both modes
        return self.update(state)

    def update(self, state: RobotState) -> Decision:
        t0 = time.perf_counter()
        pool = self.pool
        self._plan_step(state)
        self._follow_from(state)
        pool.prune(np.asarray(state.q), float(state.t))
        if not pool.active.any():  # no plan yet (profile without heuristic agents or wait)
            # the paper's rule: no prediction matches the real robot any more
            if pool.created and not self.config.fallback_progress:
                self.fallback = True
            self.plan_ms.append((time.perf_counter() - t0) * 1e3)
            return self._reactive(state)
        ev = pool.evaluate(state)
        decision = agent_decision(
            pool, ev, state, self.fallback, self.real_dt, self._committed(state, ev)
        )
        self.spawner.spawn(pool, ev)
        if self.refiner is not None:
            self.refiner(pool, state)
        self.fallback = decision.fallback
        self.last_params = decision.params
        self.plan_ms.append((time.perf_counter() - t0) * 1e3)
        return decision

    def _reactive(self, state: RobotState) -> Decision:
        """While no agent exists: the reactive controller with the last selected agent's
        parameters, before any with the base parameters and B_best's default (the goal
        heuristic's field vectors)."""
        params = self.last_params or self.base.replace(field=self.default_field)
        params = params.replace(
            dt=jnp.asarray(self.real_dt, self.base.dt.dtype),
            ref_t0=jnp.asarray(float(state.t), self.base.dt.dtype),
        )
        return Decision(params, self.fallback, info={"best_label": "reactive", "active": 0})

    def summary(self) -> dict[str, Any]:
        out = pool_summary(self.pool, self.plan_ms)
        if self.refiner is not None:
            out.update(self.refiner.summary())
        times = np.asarray(self.planning_times) if self.planning_times else np.zeros(1)
        out.update(
            global_planner=self.global_planner,
            plan_requests=self.requests,
            plan_results=dict(self.plans),
            planning_time_median_s=float(np.median(times)),
            worker_restarts=self.worker.restarts if self.worker is not None else 0,
            committed_at=self.committed_at,
            profile=self.profile.name,
        )
        return out

    def sense(self, world: World) -> None:
        sense_agents(self, world)

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
            self.worker = None


class _Reference:
    """A plan as configurations REF_DT apart at the agents' speed limits, and the robot's
    progress along it (the closest sample so far)."""

    def __init__(self, model, path: np.ndarray):
        ee = np.asarray(_fk_ee(model, jnp.asarray(path, model.dtype)), dtype=np.float64)
        dq_max = np.asarray(model.dq_max, dtype=np.float64) * REF_JOINT_SPEED
        self.samples = time_path(np.asarray(path), ee, dq_max, REF_SPEED, REF_DT)
        self.index = 0
        self.dtype = model.dtype

    def anchored(self, q: np.ndarray) -> np.ndarray:
        """REF_WAYPOINTS samples from the one closest to ``q`` (searched from a little behind
        the progress so far, so a robot that falls back is caught up), padded with the plan's
        last configuration."""
        ref = self.samples
        start = max(self.index - 2, 0)
        near = start + int(np.argmin(np.linalg.norm(ref[start:] - np.asarray(q), axis=1)))
        self.index = near
        window = ref[near : near + REF_WAYPOINTS]
        pad = np.repeat(ref[-1:], REF_WAYPOINTS - len(window), axis=0)
        return np.asarray(np.concatenate([window, pad]), self.dtype)  # host: agents keep NumPy


def _derive(params: ControlParams, scale: dict[str, float], absolute: dict[str, float]):
    values = {k: getattr(params, k) * v for k, v in scale.items()}
    values.update({k: jnp.asarray(v, params.dt.dtype) for k, v in absolute.items()})
    return params.replace(**values)


@jax.jit
def _fk_ee(model, path):
    """End-effector positions of a joint path (k, n)."""
    return jax.vmap(lambda q: forward_kinematics(model, q).ee_pos)(path)
