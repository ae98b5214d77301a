"""What a planner hands the real robot's control loop, and the planner interface.

Every method is a planner: ``start(state)`` once, then ``update(state)`` every ``period`` seconds
of robot time; each returns a :class:`Decision` — the parameters (gains and field vectors) the
real robot's reactive controller uses until the next decision, and whether the fallback is on.
Reactive methods decide once; agent-based methods (CFP, ICF) decide every agent cycle.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Protocol

import numpy as np
import optax

from ..agents.pool import Agent, AgentPool, Evaluation, switch_fallback
from ..agents.refine import refine
from ..agents.rollout import RobotState
from ..control import ControlParams
from ..robot.kinematics import end_effector_position
from ..world.scene import World


@dataclasses.dataclass
class Decision:
    params: ControlParams  # for the real robot (its dt)
    fallback: bool = False
    info: dict[str, Any] = dataclasses.field(default_factory=dict)  # for logs and viz


class Planner(Protocol):
    name: str
    period: float  # robot time between updates [s]; inf: never

    def start(self, state: RobotState) -> Decision: ...

    def update(self, state: RobotState) -> Decision: ...

    def summary(self) -> dict[str, Any]: ...

    def sense(self, world: World) -> None:
        """Use ``world``'s fixed cloud and index (a sensor frame) from now on."""

    def close(self) -> None: ...


class FixedPlanner:
    """A reactive method: the same parameters for the whole run."""

    period = float("inf")

    def __init__(self, name: str, params: ControlParams):
        self.name = name
        self.params = params

    def start(self, state: RobotState) -> Decision:
        return Decision(self.params)

    def update(self, state: RobotState) -> Decision:
        return Decision(self.params)

    def summary(self) -> dict[str, Any]:
        return {}

    def sense(self, world: World) -> None:
        pass  # the real robot's controller reads the cloud from the loop's world

    def close(self) -> None:
        pass


def sense_agents(planner: Any, world: World) -> None:
    """An agent planner's :meth:`Planner.sense`: its agents, their spawner and its own world
    take ``world``'s cloud, index and distance map (their goal and obstacles stay)."""
    for holder in (planner, planner.pool, planner.spawner):
        holder.world = holder.world.replace(
            cloud=world.cloud, index=world.index, distance=world.distance
        )


def agent_decision(
    pool: AgentPool,
    ev: Evaluation,
    state: RobotState,
    fallback: bool,
    real_dt: float,
    allowed: list[int] | None = None,
) -> Decision:
    """The decision of an agent planner after one evaluation: the best agent's parameters for
    the real robot (among the ``allowed`` slots if given) and the fallback's next state
    (``switch_fallback``)."""
    best = pool.select(ev, allowed)
    ee = np.asarray(end_effector_position(pool.world.model, state.q))
    now = float(np.linalg.norm(ee - np.asarray(pool.world.goal_pos)))
    slot = pool.slots[best]
    assert slot is not None
    return Decision(
        pool.best_params(real_dt, float(state.t)),
        switch_fallback(fallback, ev, now, pool.config),
        info={
            "best": best,
            "best_label": slot.label,
            "best_cost": float(ev.cost[best]),
            "active": int(ev.active.sum()),
            "evaluation": ev,
        },
    )


@functools.lru_cache(maxsize=8)
def _adam(learning_rate: float) -> optax.GradientTransformation:
    """One optimizer object per learning rate for the process: ``refine`` takes the optimizer as
    a static argument, so a new object would compile it again for every planner (every run of a
    benchmark: measured ~9 s of a 17 s run)."""
    return optax.adam(learning_rate)


class Refiner:
    """``--refine N``: after each evaluation, ``N`` optax steps (Adam, ``learning_rate``) on the
    best agent's field vectors from the real state (:func:`~icf_jax.agents.refine.refine`); if
    that lowers the agent's exact cost, the result joins the pool as a new agent, evaluated with
    all others in the next cycle — or, when it is too close to its parent to count as a new agent
    (the pool's duplicate rule), it takes the parent's place."""

    def __init__(self, steps: int, learning_rate: float = 0.02):
        if steps < 1:
            raise ValueError(f"refinement steps must be >= 1, got {steps}")
        self.steps = steps
        self.optimizer = _adam(learning_rate)
        self.added = 0
        self.replaced = 0
        self.gains: list[float] = []  # exact cost of the start minus that of the refined agent

    def __call__(self, pool: AgentPool, state: RobotState) -> None:
        if pool.best is None or pool.slots[pool.best] is None or pool.last is None:
            return
        agent = pool.slots[pool.best]
        assert agent is not None
        res = refine(
            agent.params,
            state,
            pool.world,
            pool.weights,
            self.optimizer,
            self.steps,
            pool.config.horizon,
        )
        exact = np.asarray(res.exact)
        if not np.isfinite(exact[-1]) or exact[-1] >= exact[0]:
            return
        self.gains.append(float(exact[0] - exact[-1]))
        label = agent.label if agent.label.startswith("refined:") else f"refined:{agent.label}"
        child = Agent(res.params, label, parent_cost=float(exact[-1]))
        if pool.add(child) is not None:
            self.added += 1
        else:  # a near-duplicate of its parent: refine the parent in place
            pool.replace(pool.best, child)
            self.replaced += 1

    def summary(self) -> dict[str, Any]:
        gains = np.asarray(self.gains) if self.gains else np.zeros(1)
        return {
            "refined_added": self.added,
            "refined_in_place": self.replaced,
            "refine_gain_median": float(np.median(gains)),
        }
