"""icf_jax: Informed Circular Fields, global reactive obstacle avoidance for manipulators in JAX.

The public API is the names listed here; everything else is internal. They load on first use
(PEP 562), so a process that needs only a part — the OMPL worker, which must not start JAX —
imports only that part; type checkers and editors read the imports below.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .robot.ik import IKResult as IKResult
    from .robot.ik import solve_ik as solve_ik
    from .robot.kinematics import Jacobians as Jacobians
    from .robot.kinematics import Kinematics as Kinematics
    from .robot.kinematics import body_jacobians as body_jacobians
    from .robot.kinematics import forward_kinematics as forward_kinematics
    from .robot.kinematics import jacobians as jacobians
    from .robot.kinematics import point_jacobians as point_jacobians
    from .robot.kinematics import sphere_jacobians as sphere_jacobians
    from .robot.model import RobotModel as RobotModel
    from .robot.model import panda as panda
    from .robot.so3 import rotation_error as rotation_error
    from .robot.source import PANDA_HOME as PANDA_HOME
    from .robot.source import RobotModelError as RobotModelError
    from .robot.source import RobotSource as RobotSource
    from .robot.source import load_mjmodel as load_mjmodel
    from .robot.source import mbm_panda as mbm_panda
    from .robot.source import panda_mjmodel as panda_mjmodel
    from .robot.source import panda_path as panda_path
    from .robot.source import panda_source as panda_source
    from .robot.source import robot_source as robot_source
    from .robot.source import ur5e_source as ur5e_source
    from .robot.spheres import cover_spec as cover_spec
    from .runtime import configure_low_latency as configure_low_latency
    from .world.cloud import CloudTemplate as CloudTemplate
    from .world.cloud import PointCloud as PointCloud
    from .world.cloud import cloud_at as cloud_at
    from .world.cloud import cloud_from_points as cloud_from_points
    from .world.cloud import cloud_template as cloud_template
    from .world.cloud import cluster_points as cluster_points
    from .world.cloud import estimate_normals as estimate_normals
    from .world.downsample import voxel_downsample as voxel_downsample
    from .world.generator import random_scenario as random_scenario
    from .world.mbm import MBMError as MBMError
    from .world.mbm import load_mbm_problem as load_mbm_problem
    from .world.mbm import mbm_problem_files as mbm_problem_files
    from .world.mujoco_scene import Clearance as Clearance
    from .world.mujoco_scene import Judge as Judge
    from .world.neighbours import CloudIndex as CloudIndex
    from .world.neighbours import GridSpec as GridSpec
    from .world.neighbours import build_index as build_index
    from .world.neighbours import robot_grid as robot_grid
    from .world.neighbours import workspace_grid as workspace_grid
    from .world.obstacles import Motion as Motion
    from .world.obstacles import Obstacle as Obstacle
    from .world.obstacles import ObstacleError as ObstacleError
    from .world.primitives import ObstacleSet as ObstacleSet
    from .world.primitives import obstacle_states as obstacle_states
    from .world.primitives import stack_obstacles as stack_obstacles
    from .world.retarget import for_robot as for_robot
    from .world.scenarios import SCENARIOS as SCENARIOS
    from .world.scenarios import Scenario as Scenario
    from .world.scenarios import load_scenario as load_scenario
    from .world.scene import World as World
    from .world.scene import build_world as build_world
    from .world.scene import with_fixed_cloud as with_fixed_cloud

# name -> module of the public API (kept equal to the imports above: tests/test_layers.py)
_API = {
    "IKResult": ".robot.ik",
    "solve_ik": ".robot.ik",
    "Jacobians": ".robot.kinematics",
    "Kinematics": ".robot.kinematics",
    "body_jacobians": ".robot.kinematics",
    "forward_kinematics": ".robot.kinematics",
    "jacobians": ".robot.kinematics",
    "point_jacobians": ".robot.kinematics",
    "sphere_jacobians": ".robot.kinematics",
    "RobotModel": ".robot.model",
    "panda": ".robot.model",
    "rotation_error": ".robot.so3",
    "PANDA_HOME": ".robot.source",
    "RobotModelError": ".robot.source",
    "RobotSource": ".robot.source",
    "load_mjmodel": ".robot.source",
    "mbm_panda": ".robot.source",
    "panda_mjmodel": ".robot.source",
    "panda_path": ".robot.source",
    "panda_source": ".robot.source",
    "robot_source": ".robot.source",
    "ur5e_source": ".robot.source",
    "cover_spec": ".robot.spheres",
    "configure_low_latency": ".runtime",
    "CloudTemplate": ".world.cloud",
    "PointCloud": ".world.cloud",
    "cloud_at": ".world.cloud",
    "cloud_from_points": ".world.cloud",
    "cloud_template": ".world.cloud",
    "cluster_points": ".world.cloud",
    "estimate_normals": ".world.cloud",
    "voxel_downsample": ".world.downsample",
    "random_scenario": ".world.generator",
    "MBMError": ".world.mbm",
    "load_mbm_problem": ".world.mbm",
    "mbm_problem_files": ".world.mbm",
    "Clearance": ".world.mujoco_scene",
    "Judge": ".world.mujoco_scene",
    "CloudIndex": ".world.neighbours",
    "GridSpec": ".world.neighbours",
    "build_index": ".world.neighbours",
    "robot_grid": ".world.neighbours",
    "workspace_grid": ".world.neighbours",
    "Motion": ".world.obstacles",
    "Obstacle": ".world.obstacles",
    "ObstacleError": ".world.obstacles",
    "ObstacleSet": ".world.primitives",
    "obstacle_states": ".world.primitives",
    "stack_obstacles": ".world.primitives",
    "for_robot": ".world.retarget",
    "SCENARIOS": ".world.scenarios",
    "Scenario": ".world.scenarios",
    "load_scenario": ".world.scenarios",
    "World": ".world.scene",
    "build_world": ".world.scene",
    "with_fixed_cloud": ".world.scene",
}


def __getattr__(name: str) -> Any:
    if name not in _API:
        raise AttributeError(f"module 'icf_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(_API[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))


__version__ = "0.1.0"
