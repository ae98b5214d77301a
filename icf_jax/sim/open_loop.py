"""A global planner alone: plan once (OMPL, STOMP or CHOMP), then execute the path open loop.

For static scenes only (the plan never sees an obstacle move). The joint path is timed with the
same end-effector speed limit as the reactive controllers (``v_max``) and the joint velocity
limits: each segment takes max(|dx_ee| / v_max, max_i |dq_i| / dq_max_i). The kinematic
simulation then follows it exactly, sampled at the control period, and the MuJoCo judge checks
every step as in :func:`simulate`. The planning time is the method's iteration time (the paper
marks it with *), reported in ``planner``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..control import DEFAULTS
from ..global_planning.ompl_plan import PLANNERS, RESOLUTION, PlanRequest, plan
from ..global_planning.timing import time_path
from ..robot.kinematics import forward_kinematics
from ..robot.so3 import rotation_error
from ..trajopt.plan import TRAJOPT, plan_trajopt
from ..world.scenarios import Scenario
from ..world.scene import build_world
from .simulate import RunRecorder, RunResult


def _poses(model, goal_rot, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End-effector positions (k, 3) and rotation errors to ``goal_rot`` [rad] (k,) of the
    states ``qs`` (k, n), computed in rows padded to a multiple of 1024 (10 s of control
    periods), so that paths of any length share one or a few compiled programs (every run once
    compiled its own: ~49 programs of one open-loop run)."""
    rows = -(-len(qs) // 1024) * 1024
    padded = np.concatenate([qs, np.repeat(qs[-1:], rows - len(qs), axis=0)])
    ee, err = _poses_jit(model, goal_rot, jnp.asarray(padded, model.dtype))
    return np.asarray(ee, np.float64)[: len(qs)], np.asarray(err, np.float64)[: len(qs)]


@jax.jit
def _poses_jit(model, goal_rot, qs):
    def one(q):
        kin = forward_kinematics(model, q)
        return kin.ee_pos, jnp.linalg.norm(rotation_error(goal_rot, kin.ee_rot))

    return jax.vmap(one)(qs)


def simulate_global(
    scenario: Scenario,
    planner: str = "rrtconnect",
    *,
    time_budget: float = 5.0,
    resolution: float = RESOLUTION,
    num_states: int = 64,
    spacing: float = 0.03,
    seed: int = 0,
) -> RunResult:
    """Plan ``scenario`` with one global planner and execute the path; see the module docstring.

    ``seed`` seeds the trajectory optimisers; OMPL's sampler is seeded once per process by OMPL
    itself (re-seeding it in-process is not deterministic), so OMPL runs here differ run to run.
    """
    known = PLANNERS + TRAJOPT
    if planner not in known:
        raise ValueError(f"unknown global planner {planner!r}; expected one of {known}")
    moving = [ob.name or ob.shape for ob in scenario.obstacles if ob.motion.kind != "static"]
    if moving:
        raise ValueError(
            f"global planners alone run open loop on static scenes; '{scenario.name}' has "
            f"moving obstacles {moving}"
        )
    world = build_world(scenario, spacing)
    model = world.model
    dt = DEFAULTS["dt"]
    extra: dict = {}
    if planner in TRAJOPT:
        response, extra = plan_trajopt(
            scenario.robot,
            tuple(scenario.obstacles),
            scenario.q_start,
            scenario.q_goal,
            planner,
            time_budget=time_budget,
            seed=seed,
        )
    else:
        response = plan(
            PlanRequest(
                scenario.robot,
                tuple(scenario.obstacles),
                tuple(float(x) for x in scenario.q_start),
                tuple(float(x) for x in scenario.q_goal),
                planner,
                time_budget,
                resolution,
                num_states,
            )
        )
    info = {
        "global_planner": planner,
        "plan_status": response.status,
        "planning_time_s": response.planning_time,
        "validity_checks": response.checks,
        "checks_per_s": response.checks_per_s,
        **extra,
    }
    loop = RunRecorder(scenario, world, dt)
    if response.path is None:
        loop.reason = f"no global plan ({response.status})"
        result = loop.result(planner, "open-loop", info, None)
        result.iteration_ms_median = result.iteration_ms_p99 = response.planning_time * 1e3
        return result

    path = np.asarray(response.path, np.float64)
    ee, _ = _poses(model, world.goal_rot, path)
    qs = time_path(path, ee, np.asarray(model.dq_max), DEFAULTS["v_max"], dt)
    ee_steps, rot = _poses(model, world.goal_rot, np.asarray(qs, np.float64))
    for k in range(1, len(qs)):
        loop.iters.append(0.0)  # no per-step computation: the plan is the iteration
        # the pose of the state reached, so the last step can end the run with success
        if loop.record(k, qs[k], k * dt, ee_steps[k], rot[k], False):
            break
    result = loop.result(planner, "open-loop", info, None)
    result.iteration_ms_median = result.iteration_ms_p99 = response.planning_time * 1e3
    return result
