"""The trajectory cost shared by STOMP and CHOMP: sphere obstacle cost and smoothness.

A trajectory is ``T`` interior waypoints in joint space between a fixed start and goal. The
obstacle cost follows Kalakrishnan et al. 2011 (STOMP, eq. 13): per waypoint and collision sphere
``max(eps + r - d, 0) * |x_dot|`` with ``d`` the signed distance of the sphere centre to the
closest obstacle, ``r`` its radius and ``x_dot`` its workspace speed along the trajectory (a
sphere that sweeps fast through a thin obstacle pays more). Smoothness is the sum of squared
finite-difference accelerations, ``0.5 * theta^T R theta`` with ``R = A^T A`` plus the boundary
terms of the fixed start and goal. Joint limits are a quadratic penalty beyond the limits.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._pytree import PyTree, static
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from ..world.primitives import ObstacleSet, scene_signed_distance


class TrajectoryProblem(PyTree):
    """A static scene and the joint-space boundary conditions of one trajectory optimisation."""

    model: RobotModel
    obstacles: ObstacleSet
    q_start: Float[Array, " n"]
    q_goal: Float[Array, " n"]
    epsilon: Float[Array, ""]  # clearance below which the obstacle cost starts [m]
    num_waypoints: int = static()  # interior waypoints T


def make_problem(
    model: RobotModel,
    obstacles: ObstacleSet,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    num_waypoints: int = 48,
    epsilon: float = 0.05,
) -> TrajectoryProblem:
    """A :class:`TrajectoryProblem` (checks the joint-space dimensions)."""
    n = model.num_joints
    for name, q in (("q_start", q_start), ("q_goal", q_goal)):
        if np.shape(q) != (n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be {n} finite joint positions [rad], got {q!r}")
    if num_waypoints < 2:
        raise ValueError(f"num_waypoints must be >= 2, got {num_waypoints}")
    dtype = model.dtype
    return TrajectoryProblem(
        model=model,
        obstacles=obstacles,
        q_start=jnp.asarray(q_start, dtype),
        q_goal=jnp.asarray(q_goal, dtype),
        epsilon=jnp.asarray(epsilon, dtype),
        num_waypoints=num_waypoints,
    )


def straight_line(problem: TrajectoryProblem) -> Float[Array, "T n"]:
    """Interior waypoints of the straight joint-space line from start to goal."""
    s = jnp.linspace(0.0, 1.0, problem.num_waypoints + 2)[1:-1, None]
    return problem.q_start + s * (problem.q_goal - problem.q_start)


def full_path(problem: TrajectoryProblem, theta: Float[Array, "T n"]) -> Float[Array, "T+2 n"]:
    """Start, interior waypoints, goal."""
    return jnp.concatenate([problem.q_start[None], theta, problem.q_goal[None]])


def finite_difference_matrix(num_waypoints: int) -> np.ndarray:
    """``A`` (T x T): second differences at the interior points, from the interior waypoints.

    The acceleration at interior point ``i`` is ``(A theta)_i`` plus the fixed start/goal terms;
    ``R = A^T A`` is the smoothness metric STOMP samples its noise from (covariance ``R^-1``).
    """
    t = num_waypoints
    a = -2.0 * np.eye(t) + np.eye(t, k=1) + np.eye(t, k=-1)
    return a


def obstacle_costs(
    problem: TrajectoryProblem, path: Float[Array, "P n"]
) -> tuple[Float[Array, " P"], Float[Array, " P"]]:
    """Per path point: the STOMP obstacle cost and the minimum clearance [m] of any sphere."""
    model = problem.model
    obs = problem.obstacles
    centres = jax.vmap(lambda q: forward_kinematics(model, q).sphere_pos)(path)  # (P, s, 3)
    p, s = centres.shape[:2]
    d = scene_signed_distance(obs, obs.pos0, centres.reshape(-1, 3)).min(axis=1)
    clearance = d.reshape(p, s) - model.sphere_radius[None]
    # sphere speed along the path (per waypoint step), central differences inside
    d = centres[1:] - centres[:-1]  # = np.gradient: central inside, one-sided at the ends
    vel = jnp.concatenate([d[:1], 0.5 * (d[1:] + d[:-1]), d[-1:]])
    speed = jnp.sqrt(jnp.sum(vel * vel, axis=-1) + 1e-12)
    cost = jnp.sum(jnp.maximum(problem.epsilon - clearance, 0.0) * speed, axis=1)
    return cost, clearance.min(axis=1)


def limit_cost(model: RobotModel, path: Float[Array, "P n"]) -> Float[Array, " P"]:
    """Quadratic penalty [rad^2] on the excess beyond the joint limits, per path point."""
    lo = jnp.maximum(model.q_lower - path, 0.0)
    hi = jnp.maximum(path - model.q_upper, 0.0)
    return jnp.sum(lo * lo + hi * hi, axis=1)


def smoothness(problem: TrajectoryProblem, theta: Float[Array, "T n"]) -> Float[Array, ""]:
    """Sum of squared second differences over the full path [rad^2]."""
    path = full_path(problem, theta)
    acc = path[2:] - 2.0 * path[1:-1] + path[:-2]
    return 0.5 * jnp.sum(acc * acc)


def trajectory_cost(
    problem: TrajectoryProblem,
    theta: Float[Array, "T n"],
    w_obstacle: float = 100.0,
    w_limits: float = 100.0,
) -> Float[Array, ""]:
    """The smooth total cost CHOMP descends: smoothness + weighted obstacle and limit costs."""
    path = full_path(problem, theta)
    obstacle, _ = obstacle_costs(problem, path)
    return (
        smoothness(problem, theta)
        + w_obstacle * jnp.sum(obstacle)
        + w_limits * jnp.sum(limit_cost(problem.model, path))
    )
