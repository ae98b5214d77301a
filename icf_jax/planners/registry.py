"""One registry of methods: name -> a planner built from the pieces of this package."""

from __future__ import annotations

from ..agents.pool import PoolConfig
from ..global_planning.ompl_plan import PLANNERS
from ..world.scenarios import Scenario
from ..world.scene import World, build_world
from .cfp import CFPPlanner
from .icf import ICFPlanner
from .planner import FixedPlanner, Planner
from .profile import Profile, profile, profile_params
from .reactive import REACTIVE_METHODS, reactive_params

METHODS = {
    **REACTIVE_METHODS,
    "cfp": "circular fields with predictive agents over heuristic field vectors (Becker et al.)",
    **{
        f"icf-{p}": f"informed circular fields: agents from OMPL {p} plans (Algorithms 1, 2)"
        for p in PLANNERS
    },
}
GLOBAL_METHODS = {
    **{p: f"OMPL {p} alone, executed open loop (static scenes)" for p in PLANNERS},
    "stomp": "STOMP trajectory optimisation (Kalakrishnan et al.), open loop (static scenes)",
    "chomp": "CHOMP-style gradient trajectory optimisation with optax, open loop (static scenes)",
}


def make_planner(
    method: str,
    world: World,
    scenario: Scenario,
    *,
    seed: int = 0,
    pool: PoolConfig | None = None,
    mode: str = "lockstep",
    agent_spacing: float = 0.05,
    overrides: dict[str, float] | None = None,
    refine: int = 0,
    profile_name: str | Profile = "default",
) -> Planner:
    """The planner of ``method`` for ``world`` (``overrides``: controller parameters) in the
    system ``profile_name`` (``planners.profile``: ``default`` or the ``paper`` as written).

    Agents predict with a coarser cloud (``agent_spacing`` [m] between surface points; the real
    robot's controller keeps the world's cloud): a prediction is approximate anyway, and the
    agents' cost grows with the number of points.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {sorted(METHODS)}")
    if refine and method in REACTIVE_METHODS:
        raise ValueError(f"--refine needs an agent planner (cfp, icf-*), not {method!r}")
    prof = profile(profile_name)
    overrides = {**profile_params(prof), **(overrides or {})}
    planner = _build(method, world, scenario, prof, overrides, seed, pool, mode, agent_spacing,
                     refine)  # fmt: skip
    if prof.name != "default":  # the run's method, as the suites label it
        planner.name = f"{planner.name}@{prof.name}"
    return planner


def _build(
    method: str,
    world: World,
    scenario: Scenario,
    prof: Profile,
    overrides: dict[str, float],
    seed: int,
    pool: PoolConfig | None,
    mode: str,
    agent_spacing: float,
    refine: int,
) -> Planner:
    if method in REACTIVE_METHODS:
        params = reactive_params(world, scenario.q_start, method, **overrides)
        return FixedPlanner(method, params)
    agents = build_world(scenario, agent_spacing).replace(
        goal_pos=world.goal_pos, goal_rot=world.goal_rot
    )
    if method == "cfp":
        return CFPPlanner(agents, config=pool, seed=seed, overrides=overrides, refine=refine)
    return ICFPlanner(
        agents,
        scenario,
        method.removeprefix("icf-"),
        profile=prof,
        config=pool,
        blocking=mode == "lockstep",
        seed=seed,
        overrides=overrides,
        refine=refine,
    )
