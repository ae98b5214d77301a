"""The control law: task-space forces to a joint velocity command (paper "Robot Control Signal").

    qd_d    = J_ee^# xd_ee                    (keep the current end-effector twist)
    qdd_ee  = J_ee^# f_s,ee                   (operational space, unit mass, no gravity/Coriolis)
    qdd_cp  = sum_i J_cp,i^T f_cp,i           (body control points)
    qdd_jla = k_jla (max(0, q_lo + m - q) - max(0, q - q_hi + m))   (spring off the joint limits)
    qdd_ns  = k_ns (I - J_ee^# J_ee) grad_q det(J_ee J_ee^T)   (optional, agents' parameter sets)
    qdd_pos = k_posture (I - J_ee^# J_ee) (q_posture - q)       (optional: a posture to keep)
    qd_cmd  = qd_d + (qdd_ee + qdd_cp + qdd_jla + qdd_ns) dT

J^# is the damped pseudo-inverse J^T (J J^T + lambda^2 I)^-1 with lambda^2 = lambda_0^2
(1 - (m / m_0)^2) below the manipulability threshold m_0 (m = sqrt(det J J^T)) and 0 above it
(Nakamura's singularity-robust inverse). The command then respects the joint velocity limits by
scaling the whole vector (direction kept) and the position limits by stopping a joint that would
leave its range in the next step.
"""

from __future__ import annotations

import operator
from functools import reduce

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._sums import total
from .robot.kinematics import forward_kinematics, jacobians
from .robot.model import RobotModel


@jax.custom_jvp
def _det(a: Float[Array, "m m"]) -> Float[Array, ""]:
    """det(a) from one LU factorisation (product of U's diagonal, sign from the pivots), with
    JAX's tangent rule (``jnp.linalg.det``'s, finite at singular matrices). The primal is
    explicit products: ``jnp.linalg.det`` adds five reduction kernels to every command."""
    lu, pivots, _ = jax.lax.linalg.lu(a)
    size = a.shape[0]
    swaps = total((pivots[i] != i).astype(jnp.int32) for i in range(size))
    product = reduce(operator.mul, (lu[i, i] for i in range(size)))
    return jnp.where(swaps % 2 == 1, -product, product)


@_det.defjvp
def _det_jvp(primals: tuple[Array], tangents: tuple[Array]) -> tuple[Array, Array]:
    return jax.jvp(jnp.linalg.det, primals, tangents)


def damped_pinv(
    jac: Float[Array, "m n"], lambda_0: Float[Array, ""], m_0: Float[Array, ""]
) -> Float[Array, "n m"]:
    """Singularity-robust pseudo-inverse of ``jac`` (finite at singular poses).

    J J^T + (lambda^2 + 1e-9) I is symmetric positive definite, so the inverse is two
    triangular solves on its Cholesky factor."""
    jjt = jac @ jac.T
    manip_sq = jnp.maximum(_det(jjt), 0.0)  # m^2, no sqrt: finite gradient at 0
    lam2 = jnp.where(manip_sq < m_0**2, lambda_0**2 * (1.0 - manip_sq / m_0**2), 0.0)
    eye = jnp.eye(jac.shape[0], dtype=jac.dtype)
    chol = jax.lax.linalg.cholesky(jjt + (lam2 + 1e-9) * eye, symmetrize_input=False)
    half = jax.lax.linalg.triangular_solve(chol, jac, left_side=True, lower=True)  # L^-1 J
    # J^T (L L^T)^-1 = (L^-T L^-1 J)^T
    return jax.lax.linalg.triangular_solve(
        chol, half, left_side=True, lower=True, transpose_a=True
    ).T


def joint_limit_acceleration(
    q: Float[Array, " n"],
    q_lower: Float[Array, " n"],
    q_upper: Float[Array, " n"],
    k_jla: Float[Array, ""],
    margin: Float[Array, ""],
) -> Float[Array, " n"]:
    """Spring acceleration pushing joints back once they are within ``margin`` of a limit."""
    low = jnp.where(jnp.isfinite(q_lower), jnp.maximum(0.0, q_lower + margin - q), 0.0)
    high = jnp.where(jnp.isfinite(q_upper), jnp.maximum(0.0, q - (q_upper - margin)), 0.0)
    return k_jla * (low - high)


def limit_command(
    qd: Float[Array, " n"],
    q: Float[Array, " n"],
    dq_max: Float[Array, " n"],
    q_lower: Float[Array, " n"],
    q_upper: Float[Array, " n"],
    dt: Float[Array, ""],
) -> Float[Array, " n"]:
    """Scale ``qd`` into the velocity limits, then stop joints that would leave their range."""
    ratio = dq_max / jnp.maximum(jnp.abs(qd), 1e-12)
    # explicit minimum over the joints: no reduction kernel
    scale = reduce(jnp.minimum, (ratio[i] for i in range(qd.shape[0])), jnp.ones((), qd.dtype))
    qd = qd * scale
    q_next = q + qd * dt
    lo = jnp.where(jnp.isfinite(q_lower), q_lower, q_next)
    hi = jnp.where(jnp.isfinite(q_upper), q_upper, q_next)
    return (jnp.clip(q_next, lo, hi) - q) / dt


def nullspace_manipulability(
    model: RobotModel,
    q: Float[Array, " n"],
    jac_ee: Float[Array, "6 n"],
    pinv: Float[Array, "n 6"],
) -> Float[Array, " n"]:
    """Unit-gain nullspace acceleration toward higher manipulability: the gradient of
    det(J J^T) = m^2 (finite at singularities, unlike that of m) projected on the nullspace of
    the end-effector Jacobian, so the end-effector motion is unchanged to first order."""

    def manip_sq(q):
        jac = jacobians(model, forward_kinematics(model, q)).ee
        return jnp.linalg.det(jac @ jac.T)

    grad = jax.grad(manip_sq)(q)
    return grad - pinv @ (jac_ee @ grad)  # (I - J^# J) grad, with J^# = damped_pinv


def nullspace_posture(
    q: Float[Array, " n"],
    q_posture: Float[Array, " n"],
    jac_ee: Float[Array, "6 n"],
    pinv: Float[Array, "n 6"],
) -> Float[Array, " n"]:
    """Unit-gain nullspace acceleration toward the joint posture ``q_posture`` (e.g. the end of a
    global plan), which resolves the arm's redundancy without moving the end effector."""
    e = q_posture - q
    return e - pinv @ (jac_ee @ e)


def joint_command(
    q: Float[Array, " n"],
    jac_ee: Float[Array, "6 n"],
    jac_cp: Float[Array, "k 3 n"],
    twist_ee: Float[Array, " 6"],
    f_ee: Float[Array, " 6"],
    f_cp: Float[Array, "k 3"],
    qdd_extra: Float[Array, " n"],
    dt: Float[Array, ""],
    pinv: Float[Array, "n 6"],
) -> Float[Array, " n"]:
    """qd_cmd before limits; ``qdd_extra`` holds the joint-limit (and any nullspace) term and
    ``pinv`` is :func:`damped_pinv` of ``jac_ee`` (computed once per command)."""
    qd_d = pinv @ twist_ee
    qdd_ee = pinv @ f_ee
    qdd_cp = jnp.einsum("kin,ki->n", jac_cp, f_cp)
    return qd_d + (qdd_ee + qdd_cp + qdd_extra) * dt
