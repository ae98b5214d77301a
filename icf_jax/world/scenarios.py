"""Scenarios: robot, start configuration, goal pose and obstacles; the paper's five, by name.

The paper evaluates five environments (Static 1, Static 2, Dynamic 1, Dynamic 2, Complex) but
publishes only videos of them; these are our own designs that test what the paper says each
tests (docs/scenarios.md shows and explains them). Goals are given as a reference joint
configuration ``q_goal`` found by IK (collision-free), and the goal pose is its forward
kinematics by C MuJoCo, so every goal is reachable by construction.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import mujoco
import numpy as np

from ..robot.source import RobotSource, panda_source
from .obstacles import Motion, Obstacle

DOWN = np.diag([1.0, -1.0, -1.0])  # tool z pointing down (world -z), as in the home pose


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A planning problem. Positions in m, rotations ``R_world_ee``, times in s."""

    name: str
    description: str
    robot: RobotSource
    q_start: np.ndarray
    q_goal: np.ndarray  # a collision-free configuration at the goal pose (reference only)
    goal_pos: np.ndarray
    goal_rot: np.ndarray
    obstacles: tuple[Obstacle, ...]
    time_limit: float = 60.0
    # the goal is reached within 1 cm and this orientation error [rad]; inf: position only (the
    # MotionBenchMaker convention of the robometrics evaluator, orientation reported beside it)
    rotation_tolerance: float = 0.05
    # the scene file it was read from (resolved path; None for a named or generated scenario),
    # so that a recorded run can be replayed from its result alone
    source: str | None = None

    @property
    def is_dynamic(self) -> bool:
        return any(ob.motion.kind != "static" for ob in self.obstacles)


@functools.lru_cache(maxsize=8)
def _compiled(robot: RobotSource) -> mujoco.MjModel:
    return robot.mjmodel()


def end_effector_pose(robot: RobotSource, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation of the ``ee`` site at ``q``, by C MuJoCo."""
    mj = _compiled(robot)
    data = mujoco.MjData(mj)
    data.qpos[:] = q
    mujoco.mj_kinematics(mj, data)
    site = mj.site("ee").id
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def make_scenario(
    name: str,
    description: str,
    q_start,
    q_goal,
    obstacles: tuple[Obstacle, ...],
    robot: RobotSource | None = None,
    time_limit: float = 60.0,
) -> Scenario:
    """A scenario whose goal pose is the forward kinematics of ``q_goal``."""
    robot = robot or panda_source()
    q_start = np.asarray(q_start, dtype=np.float64)
    q_goal = np.asarray(q_goal, dtype=np.float64)
    pos, rot = end_effector_pose(robot, q_goal)
    return Scenario(name, description, robot, q_start, q_goal, pos, rot, obstacles, time_limit)


def _wall_with_window(
    x: float, y: float, z: float, half_w: float, half_h: float
) -> tuple[Obstacle, ...]:
    """A 4 cm thick wall in the plane x (1.2 m wide, 1 m high) with a window centred at (y, z)."""
    top, half = 1.0, 0.6
    y0, y1 = y - half_w, y + half_w
    return (
        Obstacle(
            "box", (0.02, half, (z - half_h) / 2), (x, 0.0, (z - half_h) / 2), name="wall_bottom"
        ),
        Obstacle(
            "box",
            (0.02, half, (top - z - half_h) / 2),
            (x, 0.0, (top + z + half_h) / 2),
            name="wall_top",
        ),
        Obstacle("box", (0.02, (half - y1) / 2, half_h), (x, (half + y1) / 2, z), name="wall_left"),
        Obstacle(
            "box", (0.02, (half + y0) / 2, half_h), (x, (y0 - half) / 2, z), name="wall_right"
        ),
    )


# The paper-scale scenes (2026-12-15): straight end-effector lines of 0.95-1.2 m, detours of
# 1.2-2.9 m (the paper's paths: 1.3-2.2 m).
# Their descriptions quote what each method did there (lockstep, seed 0, this project's 2-core
# VM); docs/results.md has the table over seeds.


def static1() -> Scenario:
    return make_scenario(
        "static1",
        "Plain end-effector detour at the paper's scale: the end effector moves 1.1 m along -y "
        "(0.4 m in front of the robot, 0.3 m high, tool down) and the straight line passes 11 cm "
        "from the centre of a ball of radius 0.15 m (7 cm behind, 8 cm above it). Nothing else is "
        "in the way: every method should pass (measured: APF 1.42 m, CF 1.93 m, CFP 1.51 m, "
        "ICF-PRM 1.47 m, ICF-PRM@paper 1.52 m; the paper: 1.41-1.86 m).",
        [0.9357, 0.4297, 0.0077, -1.5462, -0.0035, 1.9759, 1.7294],
        [-0.9332, 0.4297, -0.0107, -1.5462, 0.0048, 1.9759, -0.1594],
        (Obstacle("sphere", (0.15,), (0.47, 0.0, 0.38), name="ball"),),
    )


def static2() -> Scenario:
    return make_scenario(
        "static2",
        "Looks simple, needs a complex joint motion: from the robot's side (0.05 m in front, "
        "0.6 m to the left, 0.3 m high, tool down) to a goal 0.15 m behind a wall, reached with "
        "the tool pointing forward (+x) through a 0.6 m x 0.6 m window to the right of the "
        "robot's front. The goal configurations fold the wrist (joints 5 and 6 near 2.6 rad), "
        "so the shoulder has to swing 1.5 rad while the elbow and the hand thread through the "
        "window. Measured: APF stalls 3.8 cm short, link 5 at the window's edge; CF circles "
        "until the 60 s limit; CFP's agents stall; ICF-PRM reaches it (1.49 m).",
        [1.4874, 0.1857, 0.0002, -1.9016, 0.0, 2.0874, 2.2731],
        [-0.02, -0.1986, -0.2322, -2.1817, 2.5725, 2.6697, 1.2565],
        _wall_with_window(0.45, -0.15, 0.5, 0.3, 0.3),
    )


def dynamic1() -> Scenario:
    return make_scenario(
        "dynamic1",
        "One obstacle crossing the path: as in static1 the end effector moves 1.1 m along -y, "
        "and a ball (radius 0.1 m) falls at 0.3 m/s through the middle of that path, its centre "
        "at the end effector's height 2 s after the start - about when a robot moving at "
        "0.3 m/s gets there. Measured: APF (1.37 m), CF (1.42 m), CFP (1.31 m) and ICF-PRM "
        "(1.24 m) pass; the paper's CFP collided.",
        [0.9357, 0.4297, 0.0077, -1.5462, -0.0035, 1.9759, 1.7294],
        [-0.9332, 0.4297, -0.0107, -1.5462, 0.0048, 1.9759, -0.1594],
        (
            Obstacle(
                "sphere",
                (0.1,),
                (0.45, 0.0, 0.9),
                motion=Motion.constant((0, 0, -0.3)),
                name="falling_ball",
            ),
        ),
    )


def dynamic2() -> Scenario:
    return make_scenario(
        "dynamic2",
        "Two moving obstacles: the end effector moves 1.1 m across the robot's front (0.3, 0.55, "
        "0.4) -> (0.45, -0.55, 0.3) while a ball (radius 0.08 m) swings sideways through the "
        "path's first half (0.3 m amplitude, 0.2 Hz, up to 0.38 m/s) and a box slides in "
        "(0.15 m/s) to park just before the goal from 3 s to 12 s, then rises out of the way "
        "at 0.1 m/s. Measured: APF waits behind the box and arrives after 32 s (the paper's "
        "after 34 s); CF's current takes the arm over the box and the rising box meets link 5 "
        "(14.6 s); CFP (2.13 m) and ICF-PRM (2.02 m) pass.",
        [1.0627, 0.2081, 0.0098, -1.6118, -0.0021, 1.8199, 1.8582],
        [-0.8841, 0.54, -0.0012, -1.3732, 0.0007, 1.9132, -0.1],
        (
            Obstacle(
                "sphere",
                (0.08,),
                (0.45, 0.15, 0.4),
                motion=Motion.sinusoid((0, 0.3, 0), 0.2),
                name="swinging_ball",
            ),
            Obstacle(
                "box",
                (0.05, 0.08, 0.08),
                (0.9, -0.33, 0.3),
                motion=Motion.waypoints(
                    (0, 3, 12, 18),
                    ((0.9, -0.33, 0.3), (0.45, -0.33, 0.3), (0.45, -0.33, 0.3), (0.45, -0.33, 0.9)),
                ),
                name="sliding_box",
            ),
        ),
    )


# The first, smaller designs (end-effector paths of 0.35-1.3 m), kept for regression: tests and
# the tables before 2026-12-15 use them (those tables call them by the names above).


def static1_compact() -> Scenario:
    return make_scenario(
        "static1-compact",
        "Plain end-effector detour: the straight line from start to goal (0.7 m along -y at "
        "0.35 m height) runs through a ball of radius 0.12 m, 5 cm below and 2 cm behind its "
        "centre; the end effector has to go around it while the arm itself stays clear.",
        [0.6557, 0.0507, 0.0054, -1.9473, -0.0003, 1.9980, 1.4467],
        [-0.6378, 0.0507, -0.0237, -1.9473, 0.0013, 1.9980, 0.1234],
        (Obstacle("sphere", (0.12,), (0.47, 0.0, 0.40), name="ball"),),
    )


def static2_compact() -> Scenario:
    return make_scenario(
        "static2-compact",
        "Looks simple, needs a complex joint motion: the goal is 0.15 m behind a wall, reached "
        "with the tool pointing forward (+x) through a 0.44 m x 0.40 m window. The only "
        "collision-free goal configurations have the shoulder turned by about 1.5 rad and the "
        "elbow and wrist folded (joint 5 near -2.7 rad), so the elbow has to move out of the way "
        "while the hand threads through; following the end effector's straight line puts the "
        "elbow or forearm into the wall.",
        [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
        [1.5128, -1.2715, -1.2353, -2.3326, -2.6710, 2.3810, -0.8204],
        _wall_with_window(0.45, 0.0, 0.5, 0.22, 0.20),
    )


def dynamic1_compact() -> Scenario:
    return make_scenario(
        "dynamic1-compact",
        "One obstacle crossing the path: as in static1 the end effector moves 0.7 m along -y, "
        "and a ball (radius 0.08 m) falls at 0.3 m/s through the middle of that path, crossing "
        "the end effector's height about 1.8 s after the start.",
        [0.6266, 0.0508, 0.0351, -1.9473, -0.0020, 1.9980, 1.4478],
        [-0.6349, 0.0507, -0.0267, -1.9473, 0.0015, 1.9980, 0.1233],
        (
            Obstacle(
                "sphere",
                (0.08,),
                (0.45, 0.0, 0.9),
                motion=Motion.constant((0, 0, -0.3)),
                name="falling_ball",
            ),
        ),
    )


def dynamic2_compact() -> Scenario:
    return make_scenario(
        "dynamic2-compact",
        "Two obstacles moving across a diagonal path: a ball swinging sideways (0.25 m "
        "amplitude, 0.2 Hz, up to 0.31 m/s) in the middle of the path, and a box sliding toward "
        "the robot at 0.2 m/s, then stopping; the end effector must time or bend its motion "
        "around both.",
        [0.0326, -0.1164, 0.9011, -1.8355, 0.0928, 1.7622, 1.6980],
        [-0.4874, 0.3097, -0.0130, -1.8603, 0.0048, 2.1700, 0.2829],
        (
            Obstacle(
                "sphere",
                (0.07,),
                (0.45, 0.1, 0.38),
                motion=Motion.sinusoid((0, 0.25, 0), 0.2),
                name="swinging_ball",
            ),
            Obstacle(
                "box",
                (0.06, 0.06, 0.06),
                (0.8, -0.1, 0.3),
                motion=Motion.waypoints(
                    (0, 3, 6), ((0.8, -0.1, 0.3), (0.2, -0.1, 0.3), (0.2, -0.1, 0.3))
                ),
                name="sliding_box",
            ),
        ),
    )


def complex_scene() -> Scenario:
    return make_scenario(
        "complex",
        "Over a wall, under a ceiling, past a falling ball (at the paper's scale: ICF's end "
        "effector travels about 2 m): the end effector moves from one side of the robot to the "
        "other (0.35 m in front, 0.6 m to either side, 0.2 m high, tool down) across a wall "
        "0.6 m high and 0.5 m long in the plane y = 0, under a slab 0.96 m high, while a ball "
        "(radius 0.07 m) falls at 0.1 m/s on the goal side. The way over the wall leaves "
        "0.36 m between wall and slab for the hand, so the end effector and the elbow must "
        "avoid at once. Measured (lockstep, seed 0): APF is held 7 cm from the goal by the "
        "repulsion of wall and slab until the 60 s limit; CF's current circles the wall (0.89 m "
        "from the goal at 60 s); CFP's agents circle 0.87 m from the goal until they stall; "
        "ICF-PRM reaches it in both profiles (docs/scenarios.md).",
        [1.059, 0.5741, -0.0198, -1.5814, 0.0129, 2.1554, 1.8207],
        [-1.0514, 0.5741, 0.0105, -1.5814, -0.0068, 2.1555, -0.2534],
        (
            Obstacle("box", (0.25, 0.02, 0.3), (0.5, 0.0, 0.3), name="wall"),
            Obstacle("box", (0.25, 0.2, 0.02), (0.5, 0.0, 0.98), name="slab"),
            Obstacle(
                "sphere",
                (0.07,),
                (0.45, -0.35, 0.9),
                motion=Motion.constant((0, 0, -0.1)),
                name="falling_ball",
            ),
        ),
    )


def complex_compact() -> Scenario:
    return make_scenario(
        "complex-compact",
        "The first complex scene (kept for regression; the reactive baselines solve it): "
        "simultaneous end-effector and body avoidance among static and moving obstacles: a "
        "pillar stands between start and goal next to the arm, a table below the path, a ball "
        "falls slowly (0.15 m/s) into the space the elbow and forearm sweep, and a box swings "
        "(0.3 m amplitude, 0.15 Hz) across the goal region.",
        [0.8679, 0.0926, 0.0429, -2.0263, -0.0046, 2.1188, 1.6984],
        [-0.6965, 0.1858, -0.0320, -1.9016, 0.0068, 2.0874, 0.0541],
        (
            Obstacle("cylinder", (0.05, 0.35), (0.45, 0.02, 0.35), name="pillar"),
            Obstacle("box", (0.25, 0.25, 0.02), (0.55, 0.0, 0.0), name="table"),
            Obstacle(
                "sphere",
                (0.07,),
                (0.25, -0.05, 0.75),
                motion=Motion.constant((0, 0, -0.15)),
                name="falling_ball",
            ),
            Obstacle(
                "box",
                (0.05, 0.05, 0.05),
                (0.7, -0.5, 0.45),
                motion=Motion.sinusoid((0, 0.3, 0), 0.15),
                name="swinging_box",
            ),
        ),
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "static1": static1,
    "static2": static2,
    "dynamic1": dynamic1,
    "dynamic2": dynamic2,
    "complex": complex_scene,
    "static1-compact": static1_compact,
    "static2-compact": static2_compact,
    "dynamic1-compact": dynamic1_compact,
    "dynamic2-compact": dynamic2_compact,
    "complex-compact": complex_compact,
}


def load_scenario(name: str) -> Scenario:
    """One of the named scenarios (``SCENARIOS``); raises ``ValueError`` naming the choices."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}")
    return SCENARIOS[name]()
