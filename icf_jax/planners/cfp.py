"""CFP: circular fields with predictive agents whose field vectors come from heuristics.

The pool starts with one agent per field-vector heuristic (every (control point, obstacle) pair
from that heuristic at the start pose; ``random`` several times) plus agents with other
parameter sets (by default one with the nullspace force toward higher manipulability). Every
cycle (``PoolConfig.period`` of robot time):

1. agents whose last prediction deviates from the real trajectory are deleted;
2. all agents are rolled out and costed in one batch (``AgentPool.evaluate``);
3. the best agent is selected with hysteresis; its parameters drive the real robot;
4. creation: where a control point of an agent's prediction comes within its ``d_range`` of an
   obstacle j, new agents are made from that agent with the field vectors of obstacle j (all
   control points) replaced by each heuristic evaluated at that predicted moment — best agents
   first, at most ``spawn_per_cycle`` such encounters per cycle, duplicates refused;
5. the fallback (``switch_fallback``): on when no prediction is collision-free, off again as
   soon as one is feasible.
"""

from __future__ import annotations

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
from ..control import AGENT_JLA_MARGIN, ControlParams, make_params
from ..fields.heuristics import HEURISTICS, field_vectors
from ..robot.kinematics import forward_kinematics
from ..world.scene import World, scene_cloud
from .planner import Decision, Refiner, agent_decision, sense_agents

DEFAULT_PARAM_SETS: tuple[tuple[str, dict[str, float]], ...] = (
    ("base", {}),
    ("manip", {"k_ns": 2.0}),
)


@functools.partial(jax.jit, static_argnames="heuristics")
def heuristic_field_sets(
    world: World,
    t: jax.Array,
    agent_t: jax.Array,
    points: jax.Array,
    velocities: jax.Array,
    start: jax.Array,
    key: jax.Array,
    heuristics: tuple[str, ...],
    call: jax.Array | int = -1,
) -> jax.Array:
    """Field vectors [heuristic, point, obstacle, 3] of control points at ``points`` (velocity
    ``velocities``) in the world snapshot taken at real time ``t``, ``agent_t`` later; random
    draws from ``key`` folded with the ``call`` count (inside the call: an eager fold_in cost
    ~1 ms per encounter on the host), or from ``key`` itself where ``call`` < 0."""
    key = jnp.where(call >= 0, jax.random.fold_in(key, jnp.maximum(call, 0)), key)
    snap = snapshot_world(world, t)
    cloud = scene_cloud(snap, agent_t)
    num_obstacles = world.obstacles.capacity
    sets = []
    for i, h in enumerate(heuristics):
        keys = jax.random.split(jax.random.fold_in(key, i), points.shape[0])

        def one(x, v, k, h=h):
            return field_vectors(h, cloud, x, v, world.goal_pos, start, num_obstacles, k)

        sets.append(jax.vmap(one)(points, velocities, keys))
    return jnp.stack(sets)


class EncounterSpawner:
    """Step 4 of the module docstring: agents made where predictions meet obstacles.

    Shared by CFP and ICF. Heuristic field vectors are drawn with their own random key per call
    (``seed``, call count), so a run is reproducible.
    """

    def __init__(self, world: World, heuristics: tuple[str, ...], seed: int, spawn_per_cycle: int):
        self.world = world
        self.heuristics = heuristics
        self.spawn_per_cycle = spawn_per_cycle
        self.key = jax.random.PRNGKey(seed)
        self.calls = 0  # heuristic evaluations so far (each draws its own random key)
        self.start_pos: jax.Array | None = None  # the run's start (goal-line heuristic)

    def field_sets(self, t: float, agent_t: float, points, velocities) -> np.ndarray:
        """Field vectors [heuristic, point, obstacle, 3] (see :func:`heuristic_field_sets`)."""
        assert self.start_pos is not None
        call = self.calls  # a Python int: the same abstract value as the default
        self.calls += 1
        dtype = np.dtype(self.world.model.dtype)  # NumPy arguments: converted by the call itself
        sets = heuristic_field_sets(
            self.world,
            np.asarray(t, dtype),
            np.asarray(agent_t, dtype),
            np.asarray(points, dtype),
            np.asarray(velocities, dtype),
            self.start_pos,
            self.key,
            self.heuristics,
            call,
        )
        return np.asarray(sets)

    def labels(self) -> list[str]:
        seen: dict[str, int] = {}
        out = []
        for h in self.heuristics:
            seen[h] = seen.get(h, 0) + 1
            out.append(h if self.heuristics.count(h) == 1 else f"{h}{seen[h]}")
        return out

    def spawn(self, pool: AgentPool, ev: Evaluation) -> int:
        """Add the children of the cheapest agents' encounters; returns the encounters used."""
        cfg = pool.config
        events = 0
        for a in np.argsort(ev.cost):
            agent = pool.slots[a]
            if events >= self.spawn_per_cycle or agent is None or not np.isfinite(ev.cost[a]):
                break
            near = ev.cp_distance[a].min(axis=1) < float(agent.params.d_range)  # (t, obstacle)
            for j in np.flatnonzero(near.any(axis=0)):
                if events >= self.spawn_per_cycle:
                    break
                e = int(np.argmax(near[:, j]))
                points = np.concatenate([ev.ee_pos[a, e][None], ev.cp_pos[a, e]])
                lo, hi = max(e - 1, 0), min(e + 1, cfg.horizon)
                nxt = np.concatenate([ev.ee_pos[a, hi][None], ev.cp_pos[a, hi]])
                prv = np.concatenate([ev.ee_pos[a, lo][None], ev.cp_pos[a, lo]])
                vel = (nxt - prv) / max(hi - lo, 1) / cfg.agent_dt
                sets = self.field_sets(ev.t, ev.offset[a] + e * cfg.agent_dt, points, vel)
                events += 1
                parent = np.asarray(agent.params.field)
                for label, new in zip(self.labels(), sets, strict=True):
                    field = parent.copy()
                    field[:, j] = new[:, j]
                    child = Agent(
                        with_field(agent.params, field),
                        f"{agent.label}>{label}@{j}",
                        parent_cost=float(ev.cost[a]),
                        plan=agent.plan,
                    )
                    pool.add(child)
        return events


def with_field(params: ControlParams, field: np.ndarray) -> ControlParams:
    return params.replace(field=np.asarray(field, params.field.dtype))


class CFPPlanner:
    """Predictive agents over heuristic field vectors (see the module docstring)."""

    name = "cfp"

    def __init__(
        self,
        world: World,
        *,
        config: PoolConfig | None = None,
        heuristics: tuple[str, ...] = HEURISTICS,
        num_random: int = 2,
        param_sets: tuple[tuple[str, dict[str, float]], ...] = DEFAULT_PARAM_SETS,
        real_dt: float = 0.01,
        spawn_per_cycle: int = 2,
        seed: int = 0,
        overrides: dict[str, float] | None = None,
        refine: int = 0,
    ):
        unknown = set(heuristics) - set(HEURISTICS)
        if unknown:
            raise ValueError(f"unknown heuristics {sorted(unknown)}; expected some of {HEURISTICS}")
        if num_random < 0 or spawn_per_cycle < 0:
            raise ValueError("num_random and spawn_per_cycle must be >= 0")
        self.world = world
        self.pool = AgentPool(world, config)
        self.config = self.pool.config
        self.period = self.config.period
        self.real_dt = real_dt
        names = [h for h in heuristics if h != "random"]
        if "random" in heuristics:
            names += ["random"] * num_random
        self.heuristics = tuple(names)
        self.spawner = EncounterSpawner(world, self.heuristics, seed, spawn_per_cycle)
        self.refiner = Refiner(refine) if refine else None
        dt = self.config.agent_dt
        self.param_sets = [
            (
                label,
                make_params(
                    world.model,
                    world.obstacles.capacity,
                    "cf-fixed",
                    dt=dt,
                    **{"jla_margin": AGENT_JLA_MARGIN, **(overrides or {}), **extra},
                ),
            )
            for label, extra in param_sets
        ]
        self.fallback = False
        self.plan_ms: list[float] = []

    # -- the planner interface ----------------------------------------------------------------
    def start(self, state: RobotState) -> Decision:
        model = self.world.model
        kin = forward_kinematics(model, state.q)
        spawner = self.spawner
        spawner.start_pos = kin.ee_pos
        points = np.concatenate([np.asarray(kin.ee_pos)[None], np.asarray(kin.cp_pos)])
        sets = spawner.field_sets(float(state.t), 0.0, points, np.zeros_like(points))
        self.pool.clear()
        base_label, base = self.param_sets[0]
        labels = spawner.labels()
        for label, field in zip(labels, sets, strict=True):
            self.pool.add(Agent(with_field(base, field), f"{base_label}:{label}"))
        for label, params in self.param_sets[1:]:  # other parameter sets: goal heuristic
            self.pool.add(Agent(with_field(params, sets[0]), f"{label}:{labels[0]}"))
        return self.update(state)

    def update(self, state: RobotState) -> Decision:
        t0 = time.perf_counter()
        pool = self.pool
        pool.prune(np.asarray(state.q), float(state.t))
        if not pool.active.any():  # everything deviated: start over from here
            return self.start(state)
        ev = pool.evaluate(state)
        decision = agent_decision(pool, ev, state, self.fallback, self.real_dt)
        self.spawner.spawn(pool, ev)
        if self.refiner is not None:
            self.refiner(pool, state)
        self.fallback = decision.fallback
        self.plan_ms.append((time.perf_counter() - t0) * 1e3)
        return decision

    def summary(self) -> dict[str, Any]:
        out = pool_summary(self.pool, self.plan_ms)
        return out if self.refiner is None else {**out, **self.refiner.summary()}

    def sense(self, world: World) -> None:
        sense_agents(self, world)

    def close(self) -> None:
        pass
