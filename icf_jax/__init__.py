"""icf_jax: Informed Circular Fields, global reactive obstacle avoidance for manipulators in JAX.

The public API is the names imported here; everything else is internal.
"""

from .robot.ik import IKResult as IKResult
from .robot.ik import solve_ik as solve_ik
from .robot.kinematics import Jacobians as Jacobians
from .robot.kinematics import Kinematics as Kinematics
from .robot.kinematics import body_jacobians as body_jacobians
from .robot.kinematics import forward_kinematics as forward_kinematics
from .robot.kinematics import jacobians as jacobians
from .robot.kinematics import point_jacobians as point_jacobians
from .robot.kinematics import sphere_jacobians as sphere_jacobians
from .robot.model import PANDA_HOME as PANDA_HOME
from .robot.model import RobotModel as RobotModel
from .robot.model import RobotModelError as RobotModelError
from .robot.model import RobotSource as RobotSource
from .robot.model import load_mjmodel as load_mjmodel
from .robot.model import mbm_panda as mbm_panda
from .robot.model import panda as panda
from .robot.model import panda_mjmodel as panda_mjmodel
from .robot.model import panda_path as panda_path
from .robot.model import panda_source as panda_source
from .robot.model import robot_source as robot_source
from .robot.model import ur5e_source as ur5e_source
from .robot.so3 import rotation_error as rotation_error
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
from .world.primitives import Motion as Motion
from .world.primitives import Obstacle as Obstacle
from .world.primitives import ObstacleError as ObstacleError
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

__version__ = "0.1.0"
