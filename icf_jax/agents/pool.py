"""The agent pool: fixed slots of predictive agents, all evaluated in one batched rollout.

An agent is one parameter set (gains, nullspace weight) with one field-vector set
``field[cp, obstacle]`` (a ``ControlParams``). The pool holds at most ``capacity`` agents; each
cycle every agent predicts ``horizon`` steps of ``agent_dt`` (the paper's n_ps) in a snapshot of
the world and is evaluated with the cost function. Where the prediction starts is
``PoolConfig.continued``:

- restarted (``False``, this library's default): every cycle from the real robot's current
  state, so each prediction covers the next ``horizon`` steps;
- continued (``True``, the paper's section 4.3): an agent goes on from where its prediction
  ended, chunk after chunk of n_ps steps, until it reaches the goal, collides or has predicted
  ``prediction_limit`` seconds; its cost is that of the whole prediction from the real robot's
  current time on (``cost.merge_stats``). The paper's waiting queue hands agents to a few
  compute slots in turn; here the batch is the slots, so every agent gets its next chunk every
  cycle and none waits. Pinned agents restart every cycle.

Empty slots are filled with a copy of an agent and masked, so the batch shape never changes and
creating or deleting agents never recompiles (both modes run the same compiled function).

What the pool decides (host side, NumPy):

- selection with hysteresis: a new best agent replaces the current one only if its cost is below
  ``hysteresis`` (0.9) times the current best's cost of the same cycle;
- deletion: an agent whose prediction, at the current time, is more than ``deviation`` from the
  real end effector is removed (the real robot went elsewhere); pinned agents are kept, and the
  best one too where predictions restart (continued, any trajectory point that deviates deletes
  its agent, as the paper has it);
- admission: a new agent takes a free slot, or replaces the worst agent (not the best, not a
  pinned one, not one admitted since the last evaluation) whose cost is above the cost of the
  agent it was derived from; agents with the same gains and (nearly) the same field vectors as
  one that stays (any agent but the one the newcomer replaces) are refused;
- the fallback (:func:`switch_fallback`): on when no prediction is collision-free, off again as
  soon as one is feasible — collision-free and ending at the goal, or (``fallback_progress``,
  this library's default) at least ``progress`` closer to it than the robot is now. The paper
  (section 4.4) switches it off only on a feasible trajectory to the goal, and on also when no
  prediction matches the real robot any more (every agent deleted): ``fallback_progress=False``.
"""

from __future__ import annotations

import dataclasses
import functools
import re

import jax
import jax.numpy as jnp
import numpy as np

from ..control import ControlParams
from ..robot.kinematics import end_effector_position
from ..world.scene import World
from .batch import AgentTrace, predict_batch, snapshot_world
from .cost import (
    CostStats,
    CostTerms,
    CostWeights,
    default_cost_weights,
    empty_stats,
    merge_stats,
    stats_cost,
    trace_stats,
)
from .rollout import RobotState


@dataclasses.dataclass(frozen=True)
class PoolConfig:
    """Sizes and rules of the pool (times in s, distances in m)."""

    capacity: int = 12  # agent slots (static batch size)
    horizon: int = 40  # steps per prediction (n_ps)
    agent_dt: float = 0.05  # step of the predictions
    period: float = 0.1  # time between agent cycles (lockstep: every period/dt control steps)
    hysteresis: float = 0.9
    deviation: float = 0.05
    goal_tolerance: float = 0.02  # a prediction ending this close to the goal reached it
    progress: float = 0.01  # a feasible prediction ends at least this much closer to the goal
    duplicate: float = 0.2  # field sets closer than this (max abs difference) are duplicates
    continued: bool = False  # predictions go on chunk after chunk (module docstring)
    prediction_limit: float = 30.0  # s: a continued prediction stops after this much
    fallback_progress: bool = True  # progress toward the goal also ends the fallback

    def __post_init__(self):
        for name in ("capacity", "horizon"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"PoolConfig.{name} must be a positive integer, got {value!r}")
        for name in (
            "agent_dt",
            "period",
            "deviation",
            "goal_tolerance",
            "duplicate",
            "prediction_limit",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"PoolConfig.{name} must be finite and > 0, got {value!r}")
        if not 0 < self.hysteresis <= 1:
            raise ValueError(f"PoolConfig.hysteresis must be in (0, 1], got {self.hysteresis}")


@dataclasses.dataclass
class Agent:
    """One agent of the pool (host side): its parameters and where it came from."""

    params: ControlParams  # unbatched, dt = the prediction step
    label: str  # how its field vectors were made, e.g. "goal" or "goal>velocity@2"
    parent_cost: float = np.inf  # cost of the agent it was derived from when it was made
    # kept until its owner removes it: never deleted for deviation nor evicted by a newcomer
    # (e.g. a plan follower, re-anchored at the real state every cycle)
    pinned: bool = False
    plan: int | None = None  # the global plan whose reference it follows (plan followers)
    prediction: Prediction | None = None  # its continued prediction so far (PoolConfig.continued)

    def __post_init__(self):
        # parameters live on the host: the pool stacks and compares them every cycle, and a
        # child made from a host parent converts only what changed (a device array per leaf
        # cost ~0.5 ms an agent in the admissions' duplicate check)
        self.params = jax.tree.map(np.asarray, self.params)


@dataclasses.dataclass
class Prediction:
    """A continued prediction (host side): where it started and ended, and its cost stats."""

    origin: float  # real time it starts from [s]
    q: np.ndarray  # joint positions and velocities at its end
    dq: np.ndarray
    steps: int  # agent steps predicted so far
    ee: np.ndarray  # (steps + 1, 3) end-effector positions, agent_dt apart from ``origin``
    stats: CostStats  # NumPy leaves
    done: bool = False  # reached the goal, collided or ran out: no further chunks


@dataclasses.dataclass
class Evaluation:
    """One cycle's predictions and costs of every slot (NumPy; inactive slots: cost inf)."""

    t: float  # real time of the evaluation [s]
    active: np.ndarray  # (capacity,) bool
    cost: np.ndarray  # (capacity,)
    terms: dict[str, np.ndarray]  # weighted cost terms, each (capacity,)
    min_clearance: np.ndarray  # (capacity,) over each whole prediction [m]
    goal_distance: np.ndarray  # (capacity,) end-effector goal distance where it ends [m]
    # this cycle's chunk of each prediction, starting ``offset`` [s] after ``t``
    offset: np.ndarray  # (capacity,)
    ee_pos: np.ndarray  # (capacity, horizon + 1, 3)
    cp_pos: np.ndarray  # (capacity, horizon + 1, k, 3)
    cp_distance: np.ndarray  # (capacity, horizon + 1, k + 1, num_obstacles)


@functools.partial(jax.jit, static_argnames="horizon")
def _evaluate(
    params: ControlParams,
    start: RobotState,
    t: jax.Array,
    world: World,
    weights: CostWeights,
    horizon: int,
    prior: CostStats,
    continued: jax.Array,
    advance: jax.Array,
    consumed: jax.Array,
) -> tuple[RobotState, AgentTrace, CostStats, CostTerms]:
    """Every slot's next chunk from ``start`` (agent time ``start.t`` after real time ``t``) and
    the stats of its whole prediction: the chunk's alone, or ``prior``'s merged with it where
    ``continued``, or ``prior`` unchanged where not ``advance``. The cost counts the path from
    the real robot's current time on: ``consumed`` [m] of each prediction lies behind it."""
    snap = snapshot_world(world, t)
    final, trace = predict_batch(params, start, snap, horizon)
    stats_of = jax.vmap(trace_stats, in_axes=(0, None, None, 0))
    chunk = stats_of(trace, snap, weights, continued)
    merged = jax.vmap(merge_stats)(prior, chunk)

    def pick(m, c, p):
        return jnp.where(advance, jnp.where(continued, m, c), p)

    stats = jax.tree.map(pick, merged, chunk, prior)
    ahead = stats.replace(path=stats.path - consumed)
    terms = jax.vmap(stats_cost, in_axes=(0, None))(ahead, weights)
    return final, trace, stats, terms


def _host_params(params: ControlParams) -> tuple[np.ndarray, np.ndarray]:
    """``params``' field vectors and its other leaves (gains, references) flattened into one
    float64 vector (bools and integers exactly), both NumPy: a duplicate has equal vectors."""
    field = params.field
    flat = [np.asarray(x).ravel() for x in jax.tree.leaves(params) if x is not field]
    # concatenate promotes bools, integers and float32 to a type holding them exactly
    gains = np.concatenate(flat).astype(np.float64) if flat else np.zeros(0)
    return np.asarray(field), gains


class _SlotTable:
    """Every slot's parameters stacked on the host, a row per slot, rewritten only where a slot
    changed hands: the batch's inputs and the admissions' duplicate check read whole arrays
    instead of stacking every agent's leaves anew (an ICF-PRM cycle on static1 makes ~17
    admissions into 20 slots: a duplicate check took 0.21 ms, now 0.02-0.06; docs/benchmarks.md).
    A slot's row holds the parameters of the agent whose ``params`` object it was written from
    (``holder``); a free slot keeps the last parameters written there, or the first agent's
    (its rollout is masked: any valid parameters do)."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.holder: list[ControlParams | None] = [None] * capacity
        self.written = np.zeros(capacity, bool)
        self.treedef: jax.tree_util.PyTreeDef | None = None
        self.leaves: list[np.ndarray] = []
        self.fields = np.zeros(0)  # (capacity, k, num_obstacles, 3)
        self.gains = np.zeros(0)  # (capacity, g) float64: _host_params' second vector

    def sync(self, slots: list[Agent | None]) -> None:
        """Rewrite the rows whose slot changed since the last call."""
        first = next((a.params for a in slots if a is not None), None)
        if first is None:
            return
        for i, agent in enumerate(slots):
            if agent is not None and self.holder[i] is not agent.params:
                self._write(i, agent.params)
                self.holder[i] = agent.params
            elif agent is None:
                self.holder[i] = None
                if not self.written[i]:
                    self._write(i, first)

    def _write(self, row: int, params: ControlParams) -> None:
        leaves, treedef = jax.tree.flatten(params)
        field, gains = _host_params(params)
        if self.treedef is None or treedef != self.treedef:  # first, or other static fields
            if self.treedef is not None and self.written.any():
                raise ValueError(
                    f"agents of one pool share their parameters' structure; got {treedef}, "
                    f"expected {self.treedef}"
                )
            self.treedef = treedef
            self.leaves = [
                np.zeros((self.capacity, *np.shape(x)), np.asarray(x).dtype) for x in leaves
            ]
            self.fields = np.zeros((self.capacity, *field.shape), field.dtype)
            self.gains = np.zeros((self.capacity, gains.size))
        for stacked, leaf in zip(self.leaves, leaves, strict=True):
            stacked[row] = leaf
        self.fields[row], self.gains[row] = field, gains
        self.written[row] = True

    def params(self) -> ControlParams:
        """The stacked parameters, a leading slot axis (copies: the batch may keep them)."""
        assert self.treedef is not None
        return jax.tree.unflatten(self.treedef, [x.copy() for x in self.leaves])


class AgentPool:
    """Slots of agents over one world; see the module docstring for the rules."""

    def __init__(
        self, world: World, config: PoolConfig | None = None, weights: CostWeights | None = None
    ):
        self.world = world
        self.config = config or PoolConfig()
        self.weights = weights or default_cost_weights(world.model.dtype)
        self.slots: list[Agent | None] = [None] * self.config.capacity
        self._table = _SlotTable(self.config.capacity)  # the slots' parameters, stacked
        self._empty = jax.tree.map(np.asarray, empty_stats(np.dtype(world.model.dtype)))
        self._empty_prior = jax.tree.map(
            lambda x: np.repeat(x[None], self.config.capacity, axis=0), self._empty
        )
        self.best: int | None = None
        self.last: Evaluation | None = None
        self.fresh: set[int] = set()  # slots filled since the last evaluation
        self.created = 0
        self.deleted = 0  # removed: deviation from the real robot (prune) or by hand (remove)
        self.evicted = 0  # replaced by a newcomer on admission
        self.switches = 0
        self.best_costs: list[float] = []  # the selected agent's predicted cost, every cycle
        self.selected: dict[str, int] = {}  # cycles each kind of agent was the selected one

    # -- membership ---------------------------------------------------------------------------
    @property
    def active(self) -> np.ndarray:
        return np.array([a is not None for a in self.slots])

    def _pinned(self, slot: int) -> bool:
        agent = self.slots[slot]
        return agent is not None and agent.pinned

    def _is_duplicate(self, params: ControlParams, leaving: int | None = None) -> bool:
        """Same gains and field vectors within ``duplicate`` (max abs difference) as an agent
        that stays (the agent of slot ``leaving``, which the newcomer replaces, does not): one
        comparison against the stacked slots (``_SlotTable``)."""
        others = self.active
        if leaving is not None:
            others[leaving] = False
        if not others.any():
            return False
        table = self._table
        table.sync(self.slots)
        field = np.asarray(params.field)  # agents' parameters are NumPy already (Agent)
        if table.fields.shape[1:] != field.shape:
            raise ValueError(
                f"agent field vectors of shape {field.shape}, the pool's agents have "
                f"{table.fields.shape[1:]}"
            )
        diff = np.abs(table.fields - field).reshape(self.config.capacity, -1).max(axis=1)
        near = others & (diff < self.config.duplicate)
        if not near.any():  # the usual case: the gains need not be compared
            return False
        gains = _host_params(params)[1]
        return bool(np.any(np.all(table.gains[near] == gains, axis=1)))

    def add(self, agent: Agent) -> int | None:
        """Admit ``agent`` (free slot, else replace a worse agent); its slot or None."""
        if agent.params.method != "cf-fixed":
            raise ValueError(f"agents use the cf-fixed control law, got {agent.params.method!r}")
        field = np.asarray(agent.params.field)
        if not np.all(np.isfinite(field)):
            raise ValueError(f"agent {agent.label!r} has non-finite field vectors")
        free = [i for i, a in enumerate(self.slots) if a is None]
        if free:
            slot = free[0]
            if self._is_duplicate(agent.params):
                return None
        else:
            cost = self.last.cost if self.last is not None else np.full(len(self.slots), np.inf)
            # never the best, nor an agent admitted since the last evaluation (its cost is not
            # known yet: replacing it would let one admission round keep only its last agent)
            worse = [
                i
                for i in np.argsort(-cost)
                if i != self.best
                and i not in self.fresh
                and not self._pinned(i)
                and cost[i] > agent.parent_cost
            ]
            if not worse:
                return None
            slot = int(worse[0])
            if self._is_duplicate(agent.params, leaving=slot):
                return None
            self.evicted += 1
        self.slots[slot] = agent
        self.fresh.add(slot)
        if self.last is not None:  # not evaluated yet: cannot be selected before the next cycle
            self.last.cost[slot] = np.inf
            self.last.active[slot] = False
        self.created += 1
        return slot

    def replace(self, slot: int, agent: Agent) -> None:
        """Put ``agent`` in an occupied ``slot`` in place of its agent (a refined or updated
        version of it: no admission rules, its last cost stays until the next evaluation)."""
        if self.slots[slot] is None:
            raise ValueError(f"slot {slot} is empty; use add()")
        self.slots[slot] = dataclasses.replace(agent, prediction=None)  # it predicts anew

    def remove(self, slot: int) -> None:
        if self.slots[slot] is not None:
            self.slots[slot] = None
            self.deleted += 1
        if self.best == slot:
            self.best = None

    def clear(self) -> None:
        self.slots = [None] * self.config.capacity
        self.best, self.last = None, None
        self.fresh.clear()

    # -- one cycle ----------------------------------------------------------------------------
    def prune(self, q: np.ndarray, t: float) -> list[int]:
        """Delete agents whose prediction at time ``t`` is more than ``deviation`` from the real
        end effector at joint positions ``q`` (see the module docstring for who is kept)."""
        last = self.last
        if last is None:
            return []
        cfg = self.config
        model = self.world.model  # NumPy in: jnp.asarray costs ~40-150 us per call here
        ee = np.asarray(end_effector_position(model, np.asarray(q, model.dtype)))
        gone = []
        for i, agent in enumerate(self.slots):
            if agent is None or agent.pinned:
                continue
            if cfg.continued:
                p = agent.prediction
                if p is None:
                    continue
                index = min(max(int(round((t - p.origin) / cfg.agent_dt)), 0), p.steps)
                predicted = p.ee[index]
            else:
                index = int(round((t - last.t) / cfg.agent_dt))
                if i == self.best or not last.active[i] or not 0 <= index <= cfg.horizon:
                    continue
                predicted = last.ee_pos[i, index]
            if np.linalg.norm(predicted - ee) > cfg.deviation:
                self.remove(i)
                gone.append(i)
        return gone

    def evaluate(self, state: RobotState) -> Evaluation:
        """Predict every agent's next chunk (from ``state``, real time ``state.t``, or from where
        its prediction ended) and cost its prediction."""
        active = self.active
        if not active.any():
            raise RuntimeError("the agent pool is empty; add an agent first")
        cfg = self.config
        now = float(state.t)
        self._table.sync(self.slots)
        params = self._table.params()
        n = cfg.capacity
        dtype = np.dtype(self.world.model.dtype)
        q0 = np.repeat(np.asarray(state.q, dtype)[None], n, axis=0)
        dq0 = np.repeat(np.asarray(state.dq, dtype)[None], n, axis=0)
        t0 = np.zeros(n, dtype)
        continued = np.zeros(n, bool)
        advance = np.ones(n, bool)
        consumed = np.zeros(n, dtype)
        priors = [self._empty] * n
        predictions = [self._prediction(i) for i in range(n)]
        for i, p in enumerate(predictions):
            if p is None:
                continue
            priors[i] = p.stats
            behind = min(max(int(round((now - p.origin) / cfg.agent_dt)), 0), p.steps)
            consumed[i] = np.sum(np.linalg.norm(np.diff(p.ee[: behind + 1], axis=0), axis=-1))
            if p.done:
                advance[i] = False
            else:
                continued[i] = True
                q0[i], dq0[i] = p.q, p.dq
                t0[i] = max(p.origin + p.steps * cfg.agent_dt - now, 0.0)
        if any(p is not None for p in predictions):
            prior = jax.tree.map(lambda *xs: np.stack(xs), *priors)
        else:  # predictions restart: every slot's prior is the empty one
            prior = self._empty_prior
        # host arrays, converted by the jitted call itself (an eager jnp.asarray each cost
        # ~40-150 us on 2 CPU cores)
        fallback = np.zeros(n, dtype)
        start = RobotState(q=q0, dq=dq0, t=t0, fallback=fallback)  # type: ignore[arg-type]
        # moving obstacles are predicted at constant velocity: snapshot at the real time
        out = _evaluate(
            params,
            start,
            state.t,
            self.world,
            self.weights,
            cfg.horizon,
            prior,
            continued,
            advance,
            consumed,
        )
        # per leaf np.asarray (views of the CPU buffers): jax.device_get took 1.2 ms for these
        # 29 leaves, 0.2 ms so (docs/benchmarks.md)
        final, trace, stats, terms = jax.tree.map(np.asarray, out)
        if cfg.continued:
            self._continue(final, trace, stats, active, continued, advance, now)
        cost = np.where(active, np.asarray(terms.total, dtype=np.float64), np.inf)
        cost = np.where(np.isfinite(cost), cost, np.inf)  # a diverged prediction never wins
        ev = Evaluation(
            t=now,
            active=active,
            cost=cost,
            terms={f.name: np.asarray(getattr(terms, f.name)) for f in dataclasses.fields(terms)},
            min_clearance=np.asarray(stats.min_clearance),
            goal_distance=np.asarray(stats.goal_distance),
            offset=t0.astype(np.float64),
            ee_pos=np.asarray(trace.ee_pos),
            cp_pos=np.asarray(trace.cp_pos),
            cp_distance=np.asarray(trace.cp_distance),
        )
        self.last = ev
        self.fresh.clear()
        return ev

    def _prediction(self, slot: int) -> Prediction | None:
        """The continued prediction slot ``slot`` goes on from (None: it starts anew)."""
        agent = self.slots[slot]
        if not self.config.continued or agent is None or agent.pinned:
            return None
        return agent.prediction

    def _continue(self, final, trace, stats, active, continued, advance, now: float) -> None:
        """Store each agent's prediction after this cycle's chunk (continued predictions)."""
        cfg = self.config
        for i, agent in enumerate(self.slots):
            if agent is None or not active[i] or not advance[i]:
                continue
            s = jax.tree.map(lambda x, i=i: np.asarray(x[i]), stats)
            if continued[i]:
                p = agent.prediction
                assert p is not None
                p.ee = np.concatenate([p.ee, trace.ee_pos[i, 1:]])
                p.steps += cfg.horizon
                p.q, p.dq, p.stats = final.q[i], final.dq[i], s
            else:
                p = Prediction(now, final.q[i], final.dq[i], cfg.horizon, trace.ee_pos[i], s)
                agent.prediction = p
            p.done = bool(
                s.goal_distance < cfg.goal_tolerance
                or s.first_hit < s.samples
                or p.steps * cfg.agent_dt >= cfg.prediction_limit - 1e-9
            )

    def select(self, ev: Evaluation, allowed: list[int] | None = None) -> int:
        """The best agent after this cycle, switching only below ``hysteresis`` x the current;
        only among the ``allowed`` slots if given (the current one is left if it is not)."""
        cost = ev.cost
        if allowed is not None:
            cost = np.where(np.isin(np.arange(len(cost)), allowed), cost, np.inf)
        candidate = int(np.argmin(cost))
        current = self.best
        if current is None or not ev.active[current] or not np.isfinite(cost[current]):
            switch = True
        else:
            switch = cost[candidate] < self.config.hysteresis * cost[current]
        if switch and candidate != current:
            self.best = candidate
            self.switches += 1
        assert self.best is not None
        self.best_costs.append(float(ev.cost[self.best]))
        chosen = self.slots[self.best]
        if chosen is not None:  # which kind of agent drives the robot, cycle by cycle
            kind = re.sub(r"^plan\d+:", "plan:", chosen.label)
            self.selected[kind] = self.selected.get(kind, 0) + 1
        return self.best

    def best_params(self, dt: float, t: float = 0.0) -> ControlParams:
        """The best agent's parameters for the real robot's control period ``dt``, predicted
        from real time ``t`` [s] (a plan-following reference starts there: agents' time starts
        at 0)."""
        agent = None if self.best is None else self.slots[self.best]
        if agent is None:
            raise RuntimeError("no best agent selected yet")
        params = agent.params
        dtype = params.dt.dtype
        # NumPy scalars of the leaves' dtype: the same compiled step as device arrays, without
        # an eager conversion each (jnp.asarray ~40-150 us on 2 CPU cores)
        return params.replace(dt=np.asarray(dt, dtype), ref_t0=np.asarray(t, dtype))


def switch_fallback(
    current: bool, ev: Evaluation, goal_distance_now: float, cfg: PoolConfig
) -> bool:
    """The fallback's next state after an evaluation (see the module docstring)."""
    safe = ev.active & (ev.min_clearance > 0)
    feasible = safe & (ev.goal_distance < cfg.goal_tolerance)
    if cfg.fallback_progress:
        feasible |= safe & (ev.goal_distance < goal_distance_now - cfg.progress)
    if not safe.any():
        return True
    if feasible.any():
        return False
    return current


def pool_summary(pool: AgentPool, cycle_ms: list[float]) -> dict:
    """Counters of a run; the first cycle (which compiles the batch) is reported apart."""
    ms = np.asarray(cycle_ms[1:]) if len(cycle_ms) > 1 else np.zeros(1)
    return {
        "first_cycle_ms": cycle_ms[0] if cycle_ms else 0.0,
        "cycles": len(cycle_ms),
        "agents_created": pool.created,
        "agents_deleted": pool.deleted,
        "agents_evicted": pool.evicted,
        # the five kinds of agent selected most often, with their cycle counts
        "selected": dict(sorted(pool.selected.items(), key=lambda kv: -kv[1])[:5]),
        "best_switches": pool.switches,
        "cycle_ms_median": float(np.median(ms)),
        "cycle_ms_max": float(np.max(ms)),
        # the predicted cost of the selected agent, median over the cycles
        "best_cost_median": float(np.median(pool.best_costs)) if pool.best_costs else None,
    }
