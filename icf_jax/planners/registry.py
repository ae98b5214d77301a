"""One registry of methods: name -> a planner built from the pieces of this package."""

from __future__ import annotations

from ..agents.pool import PoolConfig
from ..agents.rollout import World
from .cfp import CFPPlanner
from .planner import FixedPlanner, Planner
from .reactive import REACTIVE_METHODS, reactive_params

METHODS = {
    **REACTIVE_METHODS,
    "cfp": "circular fields with predictive agents over heuristic field vectors (Becker et al.)",
}


def make_planner(
    method: str,
    world: World,
    q_start,
    *,
    seed: int = 0,
    pool: PoolConfig | None = None,
    overrides: dict[str, float] | None = None,
) -> Planner:
    """The planner of ``method`` for ``world`` (``overrides``: controller parameters)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {sorted(METHODS)}")
    if method in REACTIVE_METHODS:
        return FixedPlanner(method, reactive_params(world, q_start, method, **(overrides or {})))
    return CFPPlanner(world, config=pool, seed=seed, overrides=overrides)
