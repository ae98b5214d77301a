"""Profiles: how the system around the paper's equations behaves, as one frozen config.

The equations (forces, VLC, control law, Algorithms 1 and 2) are the paper's in every profile.
What differs is the system around them: how the pre-planner is budgeted and when its plans land,
which agents ICF creates, and two details of the control law. ``default`` is this library's
system, each departure measured (docs/planners.md gives each one's reason); ``paper`` is the
paper's system as written (sections 2.5, 4 and 5). An ablation switches one field of
``default`` at a time (``dataclasses.replace``), so results can say which departure earns which
success.

"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..agents.pool import PoolConfig


@dataclasses.dataclass(frozen=True)
class Profile:
    """One profile (times in s of robot time; see the module docstring)."""

    name: str
    # the pre-planner
    plan_budget: float = 0.8  # OMPL time per plan
    replan: float = 1.0  # between plan requests
    first_plan_wait: bool = True  # the robot waits for a first plan (first_budget) before moving
    first_budget: float = 10.0
    # lockstep: a plan lands ``replan`` after its request ("replan") or when its own planning
    # time has elapsed ("planning_time"), so that the run does not depend on this machine
    plan_arrival: str = "replan"
    # the agents ICF creates
    posture_pull: bool = True  # plan agents pulled in the nullspace toward the plan's end
    heuristic_agents: bool = True  # CFP's goal/goal-line/random agents beside the plan's
    encounter_agents: bool = True  # CFP's creation when a prediction meets an obstacle
    followers: bool = True  # plan-following agents (and the commitment to them)
    derived: tuple[str, ...] = ("posture", "manip", "weak")  # ICF's parameter sets beyond P_best
    # the agents' predictions restart from the real state every cycle (else they continue in
    # chunks of n_ps steps toward the goal: PoolConfig.continued)
    restarted_predictions: bool = True
    # the fallback goes off on a feasible prediction that gets closer to the goal, not only on
    # one that reaches it; and stays as it is when every agent was deleted (PoolConfig)
    fallback_progress: bool = True
    # the control law
    vlc_scales_rotation: bool = False  # k_vlc also scales the rotational VLC force (eq. 1)

    def __post_init__(self):
        for name in ("plan_budget", "replan", "first_budget"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Profile.{name} must be finite and > 0 s, got {value!r}")
        if self.plan_arrival not in ARRIVALS:
            raise ValueError(
                f"Profile.plan_arrival must be one of {ARRIVALS}, got {self.plan_arrival!r}"
            )
        unknown = sorted(set(self.derived) - set(DERIVED))
        if unknown:
            raise ValueError(f"Profile.derived: unknown sets {unknown}; expected {DERIVED}")


ARRIVALS = ("replan", "planning_time")
DERIVED = ("posture", "manip", "weak")

PROFILES: dict[str, Profile] = {
    "default": Profile("default"),
    # sections 4 and 5: T_global = 0.2 s, plans from the moving robot's current state, new agents
    # only from each plan (its three field-vector sets x P_best and the other parameter sets:
    # the nullspace manipulability force and scaled gains), predictions continued toward the goal
    # in n_ps-step chunks and deleted on deviation (4.3), the fallback on while no prediction
    # matches and off on a feasible trajectory to the goal (4.4), eq. 1's k_vlc on the whole f_vlc
    "paper": Profile(
        "paper",
        plan_budget=0.2,
        replan=0.2,
        first_plan_wait=False,
        first_budget=0.2,
        plan_arrival="planning_time",
        posture_pull=False,
        heuristic_agents=False,
        encounter_agents=False,
        followers=False,
        derived=("manip", "weak"),
        restarted_predictions=False,
        fallback_progress=False,
        vlc_scales_rotation=True,
    ),
}


# The ablation's variants: each group of fields, as the paper has them, in the default profile
# (one idea of this library per group, switched off at once).
ABLATIONS: dict[str, tuple[str, ...]] = {
    "no-planner-timing": (
        "plan_budget",
        "replan",
        "first_plan_wait",
        "first_budget",
        "plan_arrival",
    ),
    "no-posture-pull": ("posture_pull", "derived"),
    "no-heuristic-agents": ("heuristic_agents",),
    "no-encounter-agents": ("encounter_agents",),
    "no-followers": ("followers",),
    "no-restarted-predictions": ("restarted_predictions",),
    "no-fallback-progress": ("fallback_progress",),
    "no-vlc-rotation": ("vlc_scales_rotation",),
}


# what an ablation compares: the default, each variant, the paper
ABLATION_VARIANTS = ("default", *ABLATIONS, "paper")


def _ablations() -> dict[str, Profile]:
    """``no-GROUP``: the default profile with that group's fields as the paper has them
    (``icf-prm@no-followers``); the groups cover every field in which the two differ."""
    default, paper = PROFILES["default"], PROFILES["paper"]
    return {
        name: dataclasses.replace(default, name=name, **{f: getattr(paper, f) for f in fields})
        for name, fields in ABLATIONS.items()
    }


PROFILES.update(_ablations())


def profile(name: str | Profile) -> Profile:
    """The profile of that name (a :class:`Profile` passes through)."""
    if isinstance(name, Profile):
        return name
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; expected one of {sorted(PROFILES)}")
    return PROFILES[name]


def pool_config(profile: Profile, config: PoolConfig) -> PoolConfig:
    """``config`` with the pool rules the profile sets."""
    return dataclasses.replace(
        config,
        continued=not profile.restarted_predictions,
        fallback_progress=profile.fallback_progress,
    )


def profile_params(profile: Profile) -> dict[str, float]:
    """The controller parameters a profile sets (``make_params`` overrides)."""
    return {"vlc_rot_scaled": 1.0} if profile.vlc_scales_rotation else {}
