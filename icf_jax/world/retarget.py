"""A scenario made for one robot, posed for another: the same obstacles, goal pose and start
*pose* (the first robot's end-effector pose at its start configuration), with the new robot's
start and goal configurations found by IK near its home configuration
(:func:`~icf_jax.robot.ik.solve_near_home`) and checked by the judge (within the joint ranges,
free of the obstacles at t = 0)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..robot.ik import solve_near_home
from ..robot.source import RobotSource
from .mujoco_scene import check_endpoints
from .scenarios import Scenario, end_effector_pose


def for_robot(scenario: Scenario, robot: RobotSource, seed: int = 0) -> Scenario:
    """``scenario`` for ``robot`` (unchanged if it already is); ``ValueError`` (one line naming
    the pose) if the robot cannot reach the start or the goal pose, or reaches it in collision."""
    if robot == scenario.robot:
        return scenario
    rng = np.random.default_rng(seed)
    start_pos, start_rot = end_effector_pose(scenario.robot, np.asarray(scenario.q_start))
    name = robot.mjmodel().names.split(b"\0")[0].decode() or robot.path
    ends = []
    for label, pos, rot in (
        ("start", start_pos, start_rot),
        ("goal", np.asarray(scenario.goal_pos), np.asarray(scenario.goal_rot)),
    ):
        q = solve_near_home(robot, pos, rot, rng)
        if q is None:
            raise ValueError(
                f"{scenario.name}: robot '{name}' cannot reach the {label} pose at "
                f"{np.round(pos, 3).tolist()} m with its orientation"
            )
        ends.append(q)
    check_endpoints(f"{scenario.name} for '{name}'", robot, scenario.obstacles, *ends)
    return dataclasses.replace(scenario, robot=robot, q_start=ends[0], q_goal=ends[1])
