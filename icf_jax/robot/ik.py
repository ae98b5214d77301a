"""Inverse kinematics of the end-effector pose by damped least squares (jittable, vmappable),
and :func:`solve_near_home`, restarts around a robot's home configuration (host side)."""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._pytree import PyTree
from .kinematics import check_q, forward_kinematics, jacobians
from .model import RobotModel
from .so3 import rotation_error
from .source import RobotSource


class IKResult(PyTree):
    q: Float[Array, " num_joints"]
    position_error: Float[Array, ""]  # m
    rotation_error: Float[Array, ""]  # rad


def solve_ik(
    model: RobotModel,
    goal_pos: Float[ArrayLike, " 3"],
    goal_rot: Float[ArrayLike, "3 3"],
    q_init: Float[ArrayLike, " num_joints"],
    iterations: int = 200,
    damping: float = 0.05,
    max_step: float = 0.3,
) -> IKResult:
    """Joint positions within limits whose end-effector pose approaches the goal.

    Each iteration takes a damped least-squares step ``J^T (J J^T + damping^2 I)^-1 e`` on the
    6-d pose error e (position [m], axis-angle [rad]), limited to ``max_step`` rad, then clips to
    the joint limits. Batch restarts with ``jax.vmap(..., in_axes=(None, None, None, 0))``.
    """
    q0 = check_q(model, q_init)
    goal_pos = jnp.asarray(goal_pos, dtype=model.dtype)
    goal_rot = jnp.asarray(goal_rot, dtype=model.dtype)
    eye = jnp.eye(6, dtype=model.dtype)

    def error(q):
        kin = forward_kinematics(model, q)
        e = jnp.concatenate([goal_pos - kin.ee_pos, rotation_error(goal_rot, kin.ee_rot)])
        return e, kin

    def body(_, q):
        e, kin = error(q)
        jac = jacobians(model, kin).ee
        dq = jac.T @ jnp.linalg.solve(jac @ jac.T + damping**2 * eye, e)
        norm = jnp.linalg.norm(dq)
        dq = dq * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-12))
        return jnp.clip(q + dq, model.q_lower, model.q_upper)

    q = jax.lax.fori_loop(0, iterations, body, jnp.clip(q0, model.q_lower, model.q_upper))
    e, _ = error(q)
    return IKResult(
        q=q, position_error=jnp.linalg.norm(e[:3]), rotation_error=jnp.linalg.norm(e[3:])
    )


@functools.lru_cache(maxsize=4)
def _restarts(robot: RobotSource) -> tuple[RobotModel, Callable]:
    model = robot.model()
    return model, jax.jit(jax.vmap(solve_ik, in_axes=(None, None, None, 0)))


def solve_near_home(
    robot: RobotSource,
    pos: Float[np.ndarray, " 3"],
    rot: Float[np.ndarray, "3 3"],
    rng: np.random.Generator,
    restarts: int = 16,
    spread: float = 0.5,
) -> np.ndarray | None:
    """A configuration [rad] reaching the pose (1 mm, 0.01 rad), the one nearest the robot's
    ``home`` among ``restarts`` IK runs seeded at home and around it (normal, ``spread`` rad);
    None if none reaches it. Kept 1 urad inside the limits (float32 IK may end a rounding error
    beyond one: a configuration OMPL would reject as out of bounds)."""
    model, batch = _restarts(robot)
    home = robot.home_q(model.num_joints)
    seeds = home + rng.normal(0.0, spread, size=(restarts, model.num_joints))
    seeds[0] = home
    lo = np.asarray(model.q_lower, np.float64)
    hi = np.asarray(model.q_upper, np.float64)
    seeds = np.clip(seeds, lo, hi)
    res = batch(model, np.asarray(pos, np.float32), np.asarray(rot, np.float32),
                seeds.astype(np.float32))  # fmt: skip
    ok = (np.asarray(res.position_error) < 1e-3) & (np.asarray(res.rotation_error) < 1e-2)
    if not ok.any():
        return None
    q = np.clip(np.asarray(res.q, dtype=np.float64)[ok], lo + 1e-6, hi - 1e-6)
    return q[np.argmin(np.abs(q - home).sum(axis=1))]
