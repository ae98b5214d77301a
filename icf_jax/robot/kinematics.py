"""Pure-JAX forward kinematics and analytic Jacobians of a :class:`RobotModel`.

The recursion is MuJoCo's ``mj_kinematics`` (parents before children, joints applied in order
about their anchors, angles measured from ``qpos0``), unrolled over the static body tree, so
results match C MuJoCo to rounding. Jacobians are geometric: for a point ``p`` on body ``b`` and
a hinge joint ``j`` that moves ``b``, column ``j`` of the linear part is ``a_j x (p - o_j)`` and of
the angular part ``a_j`` (world axis ``a_j``, anchor ``o_j``); a slide joint gives ``a_j`` and 0.
Everything is jittable and vmappable; all outputs are in the world frame. Products run at full
float32 precision (``Precision.HIGHEST``): the TF32 default of GPUs costs about 1e-3 m here.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._pytree import PyTree
from .model import RobotModel

_HIGHEST = jax.lax.Precision.HIGHEST
_mm = partial(jnp.matmul, precision=_HIGHEST)


class Kinematics(PyTree):
    """World-frame poses of one configuration (positions in m, rotations ``R_world_x``)."""

    body_pos: Float[Array, "num_bodies 3"]
    body_rot: Float[Array, "num_bodies 3 3"]
    joint_anchor: Float[Array, "num_joints 3"]
    joint_axis: Float[Array, "num_joints 3"]
    ee_pos: Float[Array, " 3"]
    ee_rot: Float[Array, "3 3"]
    cp_pos: Float[Array, "num_cps 3"]
    sphere_pos: Float[Array, "num_spheres 3"]


class Jacobians(PyTree):
    """Jacobians w.r.t. the joint vector: ``ee`` stacks linear (rows 0-2) over angular (3-5)."""

    ee: Float[Array, "6 num_joints"]
    cp: Float[Array, "num_cps 3 num_joints"]


def check_q(model: RobotModel, q: ArrayLike) -> Array:
    """``q`` as an array of the model's dtype; raises ``ValueError`` on a wrong shape."""
    q = jnp.asarray(q)
    if q.shape != (model.num_joints,):
        raise ValueError(
            f"joint vector has shape {q.shape}, expected ({model.num_joints},) for the joints "
            f"{list(model.joint_names)} of '{model.name}'"
        )
    return q.astype(model.dtype)


def _axis_angle(axis: Array, angle: Array) -> Array:
    """Rotation matrix of ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    zero = jnp.zeros_like(x)
    k = jnp.array([[zero, -z, y], [z, zero, -x], [-y, x, zero]])
    return jnp.eye(3, dtype=axis.dtype) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * _mm(k, k)


def forward_kinematics(model: RobotModel, q: Float[ArrayLike, " num_joints"]) -> Kinematics:
    """World poses of all bodies, joint axes/anchors, end effector, control points and spheres."""
    q = check_q(model, q)
    angle = q - model.joint_ref
    joints_of: list[list[int]] = [[] for _ in range(model.num_bodies)]
    for j, b in enumerate(model.joint_body):
        joints_of[b].append(j)

    pos: list[Array] = [jnp.zeros(3, dtype=model.dtype)]
    rot: list[Array] = [jnp.eye(3, dtype=model.dtype)]
    anchors: list[Array] = [pos[0]] * model.num_joints
    axes: list[Array] = [pos[0]] * model.num_joints
    for b in range(1, model.num_bodies):
        parent = model.body_parent[b]
        p = pos[parent] + _mm(rot[parent], model.body_pos[b])
        r = _mm(rot[parent], model.body_rot[b])
        for j in joints_of[b]:
            anchors[j] = p + _mm(r, model.joint_pos[j])
            axes[j] = _mm(r, model.joint_axis[j])
            if model.joint_is_hinge[j]:
                r = _mm(r, _axis_angle(model.joint_axis[j], angle[j]))
                p = anchors[j] - _mm(r, model.joint_pos[j])
            else:
                p = p + axes[j] * angle[j]
        pos.append(p)
        rot.append(r)

    body_pos = jnp.stack(pos)
    body_rot = jnp.stack(rot)
    return Kinematics(
        body_pos=body_pos,
        body_rot=body_rot,
        joint_anchor=jnp.stack(anchors),
        joint_axis=jnp.stack(axes),
        ee_pos=_attach(body_pos, body_rot, (model.ee_body,), model.ee_pos[None])[0],
        ee_rot=_mm(body_rot[model.ee_body], model.ee_rot),
        cp_pos=_attach(body_pos, body_rot, model.cp_body, model.cp_pos),
        sphere_pos=_attach(body_pos, body_rot, model.sphere_body, model.sphere_center),
    )


@jax.jit
def end_effector_position(model: RobotModel, q: Float[ArrayLike, " num_joints"]) -> Array:
    """World end-effector position [m], jitted: for host-side loops that need it every cycle
    (eager ``forward_kinematics`` dispatches ~400 small ops, ~50 ms on 2 cores)."""
    return forward_kinematics(model, q).ee_pos


def _attach(
    body_pos: Array, body_rot: Array, bodies: tuple[int, ...], local: Float[Array, "m 3"]
) -> Float[Array, "m 3"]:
    """World positions of points given in the frames of ``bodies``."""
    idx = np.asarray(bodies, dtype=np.int32)
    return body_pos[idx] + jnp.einsum("mij,mj->mi", body_rot[idx], local, precision=_HIGHEST)


def point_jacobians(
    model: RobotModel,
    kin: Kinematics,
    bodies: tuple[int, ...],
    points: Float[Array, "m 3"],
) -> tuple[Float[Array, "m 3 num_joints"], Float[Array, "m 3 num_joints"]]:
    """Linear and angular Jacobians of world ``points`` rigidly attached to ``bodies``."""
    chain = np.asarray(model.chain, dtype=bool)[np.asarray(bodies, dtype=np.int32)]  # m, nj
    hinge = np.asarray(model.joint_is_hinge, dtype=bool)[None, :, None]
    axis = kin.joint_axis[None]  # 1, nj, 3
    lever = points[:, None, :] - kin.joint_anchor[None]  # m, nj, 3
    lin = jnp.where(hinge, jnp.cross(axis, lever), axis) * chain[..., None]
    ang = jnp.where(hinge, axis, 0.0) * chain[..., None]
    return jnp.swapaxes(lin, 1, 2), jnp.swapaxes(ang, 1, 2)


def jacobians(model: RobotModel, kin: Kinematics) -> Jacobians:
    """End-effector 6xn Jacobian and the 3xn Jacobians of all body control points."""
    bodies = (model.ee_body, *model.cp_body)
    points = jnp.concatenate([kin.ee_pos[None], kin.cp_pos], axis=0)
    lin, ang = point_jacobians(model, kin, bodies, points)
    return Jacobians(ee=jnp.concatenate([lin[0], ang[0]], axis=0), cp=lin[1:])


def body_jacobians(model: RobotModel, kin: Kinematics) -> Float[Array, "num_bodies 6 num_joints"]:
    """6xn Jacobians of every body's origin (linear over angular), as ``mj_jacBody``."""
    lin, ang = point_jacobians(model, kin, tuple(range(model.num_bodies)), kin.body_pos)
    return jnp.concatenate([lin, ang], axis=1)


def sphere_jacobians(
    model: RobotModel, kin: Kinematics
) -> Float[Array, "num_spheres 3 num_joints"]:
    """3xn linear Jacobians of every collision-sphere centre."""
    return point_jacobians(model, kin, model.sphere_body, kin.sphere_pos)[0]
