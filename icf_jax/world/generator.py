"""Seeded random scenarios that are feasible by construction and by check.

For seed s, :func:`random_scenario` draws (with ``numpy.random.default_rng(s)``):

1. start and goal end-effector positions in a box in front of the robot, at least 0.3 m apart,
   tool pointing down with a random yaw; both are solved by inverse kinematics (damped least
   squares from the home pose and perturbed seeds) — a pose IK cannot reach is redrawn;
2. 1 to ``max_obstacles`` obstacles (sphere, box or cylinder; sizes below) around the segment
   between start and goal (at 25-75 % of the way, offset up to 8 cm sideways); with probability
   ``dynamic_probability`` an obstacle moves at constant velocity (speed ``speed`` m/s, random
   direction) so that it passes its drawn point 1-4 s after the start;
3. the problem is kept only if the judge finds the start configuration clear by 3 cm during the
   first second and the goal configuration clear by 3 cm over the whole time limit (sampled
   every 0.5 s); otherwise everything is redrawn (same seed stream, so results are repeatable).
"""

from __future__ import annotations

import numpy as np

from ..robot.ik import solve_near_home
from ..robot.source import RobotSource, panda_source
from ..world.mujoco_scene import Judge
from .obstacles import Motion, Obstacle
from .scenarios import DOWN, Scenario, make_scenario

WORKSPACE_LOW = np.array([0.25, -0.55, 0.15])
WORKSPACE_HIGH = np.array([0.7, 0.55, 0.7])
CLEARANCE = 0.03  # m


def _yaw(rng) -> np.ndarray:
    a = rng.uniform(-np.pi / 2, np.pi / 2)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return rz @ DOWN


def _obstacle(rng, centre: np.ndarray, dynamic: bool, speed: tuple[float, float], k: int):
    shape = ("sphere", "box", "cylinder")[rng.integers(3)]
    size: tuple[float, ...]
    if shape == "sphere":
        size = (rng.uniform(0.04, 0.12),)
    elif shape == "box":
        size = tuple(rng.uniform(0.03, 0.12, size=3))
    else:
        size = (rng.uniform(0.03, 0.08), rng.uniform(0.05, 0.25))
    yaw = rng.uniform(0, np.pi)
    quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    motion = Motion()
    pos = centre
    if dynamic:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        velocity = direction * rng.uniform(*speed)
        pos = centre - velocity * rng.uniform(1.0, 4.0)
        motion = Motion.constant(velocity)
    return Obstacle(shape, size, tuple(pos), quat, motion, name=f"{shape}_{k}")  # type: ignore[arg-type]


def _clear(judge: Judge, q: np.ndarray, times: np.ndarray) -> bool:
    return all(judge.clearance(q, float(t)).distance > CLEARANCE for t in times)


def random_scenario(
    seed: int,
    *,
    max_obstacles: int = 4,
    dynamic_probability: float = 0.5,
    speed: tuple[float, float] = (0.1, 0.5),
    time_limit: float = 60.0,
    robot: RobotSource | None = None,
    max_attempts: int = 200,
) -> Scenario:
    """A feasible random problem for ``seed`` (see the module docstring)."""
    if max_obstacles < 1:
        raise ValueError(f"max_obstacles must be >= 1, got {max_obstacles}")
    if not 0.0 <= dynamic_probability <= 1.0:
        raise ValueError(f"dynamic_probability must be in [0, 1], got {dynamic_probability}")
    if not 0.0 < speed[0] <= speed[1]:
        raise ValueError(f"speed range must satisfy 0 < low <= high [m/s], got {speed}")
    robot = robot or panda_source()
    rng = np.random.default_rng(seed)
    for _ in range(max_attempts):
        p_start = rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH)
        p_goal = rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH)
        if np.linalg.norm(p_goal - p_start) < 0.3:
            continue
        q_start = solve_near_home(robot, p_start, _yaw(rng), rng)
        q_goal = solve_near_home(robot, p_goal, _yaw(rng), rng)
        if q_start is None or q_goal is None:
            continue
        obstacles = []
        for k in range(rng.integers(1, max_obstacles + 1)):
            u = rng.uniform(0.25, 0.75)
            centre = p_start + u * (p_goal - p_start) + rng.uniform(-0.08, 0.08, size=3)
            obstacles.append(_obstacle(rng, centre, rng.random() < dynamic_probability, speed, k))
        judge = Judge(robot, obstacles)
        if not _clear(judge, q_start, np.arange(0.0, 1.01, 0.25)):
            continue
        if not _clear(judge, q_goal, np.arange(0.0, time_limit + 1e-9, 0.5)):
            continue
        return make_scenario(
            f"random{seed}",
            f"random scenario, seed {seed}: {len(obstacles)} obstacle(s), "
            f"{sum(ob.motion.kind != 'static' for ob in obstacles)} moving",
            q_start,
            q_goal,
            tuple(obstacles),
            robot=robot,
            time_limit=time_limit,
        )
    raise RuntimeError(f"no feasible scenario for seed {seed} in {max_attempts} attempts")
