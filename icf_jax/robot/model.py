"""`RobotModel`: the kinematic tree, limits, collision spheres and control points of a serial arm.

Built from a compiled ``mujoco.MjModel``, so any MJCF or URDF that MuJoCo compiles can be used.
Conventions (documented in docs/robot.md):

- Body indices are MuJoCo's (0 is the world body), joint indices are MuJoCo's joint order; the
  joint vector ``q`` has one entry per hinge or slide joint (rad or m).
- The end effector is the site named ``ee`` (its position and frame are what the goal constrains).
- Body control points are the sites whose names start with ``cp_``, in model order.
- Collision spheres are the sphere geoms that can collide (``contype`` or ``conaffinity`` != 0).
- Joint velocity limits come from the custom numeric ``icf_velocity_limits`` (one value per
  joint, rad/s or m/s), which :func:`load_mjmodel` also fills from a URDF's ``<limit velocity>``.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float

from .._pytree import PyTree, static
from .source import (
    CP_PREFIX,
    EE_SITE,
    VELOCITY_LIMITS_NUMERIC,
    RobotModelError,
    panda_mjmodel,
)

_FREE, _BALL, _SLIDE, _HINGE = (
    int(t)
    for t in (
        mujoco.mjtJoint.mjJNT_FREE,
        mujoco.mjtJoint.mjJNT_BALL,
        mujoco.mjtJoint.mjJNT_SLIDE,
        mujoco.mjtJoint.mjJNT_HINGE,
    )
)
_JOINT_TYPE_NAMES = {_FREE: "free", _BALL: "ball", _SLIDE: "slide", _HINGE: "hinge"}
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)


class RobotModel(PyTree):
    """Static description of a serial (tree) manipulator for the pure-JAX kinematics.

    All positions are in metres, angles in radians. ``*_pos``/``*_rot`` of bodies are relative
    to the parent body (``R_parent_body``); joint anchors/axes, sphere centres, control points and
    the end-effector site are expressed in the frame of the body they are attached to.
    """

    # Leaves (arrays).
    body_pos: Float[Array, "num_bodies 3"]
    body_rot: Float[Array, "num_bodies 3 3"]
    joint_pos: Float[Array, "num_joints 3"]
    joint_axis: Float[Array, "num_joints 3"]
    joint_ref: Float[Array, " num_joints"]
    q_lower: Float[Array, " num_joints"]
    q_upper: Float[Array, " num_joints"]
    dq_max: Float[Array, " num_joints"]
    sphere_center: Float[Array, "num_spheres 3"]
    sphere_radius: Float[Array, " num_spheres"]
    cp_pos: Float[Array, "num_cps 3"]
    ee_pos: Float[Array, " 3"]
    ee_rot: Float[Array, "3 3"]
    # Static structure.
    name: str = static()
    body_names: tuple[str, ...] = static()
    body_parent: tuple[int, ...] = static()
    joint_names: tuple[str, ...] = static()
    joint_body: tuple[int, ...] = static()
    joint_is_hinge: tuple[bool, ...] = static()
    chain: tuple[tuple[bool, ...], ...] = static()
    sphere_body: tuple[int, ...] = static()
    cp_names: tuple[str, ...] = static()
    cp_body: tuple[int, ...] = static()
    ee_body: int = static()

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_bodies(self) -> int:
        return len(self.body_names)

    @property
    def num_spheres(self) -> int:
        return len(self.sphere_body)

    @property
    def num_cps(self) -> int:
        return len(self.cp_names)

    @property
    def dtype(self) -> jnp.dtype:
        return self.body_pos.dtype

    def astype(self, dtype: jnp.dtype | type) -> RobotModel:
        """The same model with every floating-point leaf cast to ``dtype``."""
        return self.replace(
            **{f: jnp.asarray(getattr(self, f), dtype=dtype) for f in _FLOAT_FIELDS}
        )

    @staticmethod
    def from_mjmodel(
        mj: mujoco.MjModel,
        *,
        ee_site: str = EE_SITE,
        cp_prefix: str = CP_PREFIX,
        velocity_limits: Sequence[float] | None = None,
        dtype: jnp.dtype | type = jnp.float32,
    ) -> RobotModel:
        """Extract the model from a compiled MuJoCo model.

        ``velocity_limits`` (one per joint) overrides the custom numeric ``icf_velocity_limits``.
        Raises :class:`RobotModelError` for unsupported joints (free, ball), mocap bodies, a
        missing end-effector site, missing velocity limits or a model without collision spheres.
        """
        return _from_mjmodel(mj, ee_site, cp_prefix, velocity_limits, dtype)


_FLOAT_FIELDS = (
    "body_pos", "body_rot", "joint_pos", "joint_axis", "joint_ref", "q_lower", "q_upper",
    "dq_max", "sphere_center", "sphere_radius", "cp_pos", "ee_pos", "ee_rot",
)  # fmt: skip


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


def _names(mj: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> tuple[str, ...]:
    return tuple(mujoco.mj_id2name(mj, obj, i) or f"#{i}" for i in range(count))


def _from_mjmodel(
    mj: mujoco.MjModel,
    ee_site: str,
    cp_prefix: str,
    velocity_limits: Sequence[float] | None,
    dtype: jnp.dtype | type,
) -> RobotModel:
    model_name = mj.names[: mj.names.index(b"\0")].decode() if mj.nnames else "robot"
    joint_names = _names(mj, mujoco.mjtObj.mjOBJ_JOINT, mj.njnt)
    body_names = _names(mj, mujoco.mjtObj.mjOBJ_BODY, mj.nbody)
    site_names = _names(mj, mujoco.mjtObj.mjOBJ_SITE, mj.nsite)

    if mj.njnt == 0:
        raise RobotModelError(f"model '{model_name}' has no joints; expected a manipulator")
    bad = [
        f"'{joint_names[j]}' ({_JOINT_TYPE_NAMES.get(int(mj.jnt_type[j]), '?')})"
        for j in range(mj.njnt)
        if int(mj.jnt_type[j]) not in (_HINGE, _SLIDE)
    ]
    if bad:
        raise RobotModelError(
            f"model '{model_name}' has unsupported joint type(s): {', '.join(bad)}; "
            "only hinge and slide joints are supported"
        )
    mocap = [body_names[b] for b in range(mj.nbody) if mj.body_mocapid[b] >= 0]
    if mocap:
        raise RobotModelError(
            f"model '{model_name}' has mocap bodies {mocap}; a robot model must not have any"
        )
    # One scalar per joint in joint order (true for hinge/slide-only models).
    assert np.array_equal(mj.jnt_qposadr, np.arange(mj.njnt))

    if ee_site not in site_names:
        raise RobotModelError(
            f"model '{model_name}' has no end-effector site '{ee_site}' (sites: "
            f'{list(site_names) or "none"}); add <site name="{ee_site}"> to the MJCF or pass '
            f"sites={{'{ee_site}': (body, position)}} to load_mjmodel"
        )
    ee_id = site_names.index(ee_site)
    cp_ids = [i for i, n in enumerate(site_names) if n.startswith(cp_prefix)]

    if velocity_limits is None:
        numeric_names = _names(mj, mujoco.mjtObj.mjOBJ_NUMERIC, mj.nnumeric)
        if VELOCITY_LIMITS_NUMERIC not in numeric_names:
            raise RobotModelError(
                f"model '{model_name}' has no joint velocity limits: add "
                f'<custom><numeric name="{VELOCITY_LIMITS_NUMERIC}" data="..."/></custom> '
                "with one value per joint, or pass velocity_limits="
            )
        velocity_limits = mj.numeric(VELOCITY_LIMITS_NUMERIC).data
    dq_max = np.asarray(velocity_limits, dtype=np.float64)
    if dq_max.shape != (mj.njnt,) or not np.all(np.isfinite(dq_max)) or np.any(dq_max <= 0):
        raise RobotModelError(
            f"velocity limits {dq_max.tolist()} invalid: expected {mj.njnt} positive finite "
            f"values for joints {list(joint_names)}"
        )

    spheres = [
        g
        for g in range(mj.ngeom)
        if int(mj.geom_type[g]) == _SPHERE and (mj.geom_contype[g] or mj.geom_conaffinity[g])
    ]
    if not spheres:
        raise RobotModelError(
            f"model '{model_name}' has no collision spheres (sphere geoms with contype or "
            "conaffinity set); the planner needs a sphere decomposition of the robot"
        )

    limited = mj.jnt_limited.astype(bool)
    q_lower = np.where(limited, mj.jnt_range[:, 0], -np.inf)
    q_upper = np.where(limited, mj.jnt_range[:, 1], np.inf)

    # chain[b][j]: joint j moves body b (j sits on b or one of its ancestors).
    chain = np.zeros((mj.nbody, mj.njnt), dtype=bool)
    for b in range(1, mj.nbody):
        chain[b] = chain[mj.body_parentid[b]]
        chain[b, mj.jnt_bodyid == b] = True

    body_rot = np.stack([_quat_to_mat(q) for q in mj.body_quat])
    ee_rot = _quat_to_mat(mj.site_quat[ee_id])

    def arr(x: np.ndarray) -> Array:
        return jnp.asarray(np.asarray(x, dtype=np.float64), dtype=dtype)

    return RobotModel(
        body_pos=arr(mj.body_pos),
        body_rot=arr(body_rot),
        joint_pos=arr(mj.jnt_pos),
        joint_axis=arr(mj.jnt_axis / np.linalg.norm(mj.jnt_axis, axis=1, keepdims=True)),
        joint_ref=arr(mj.qpos0),
        q_lower=arr(q_lower),
        q_upper=arr(q_upper),
        dq_max=arr(dq_max),
        sphere_center=arr(mj.geom_pos[spheres]),
        sphere_radius=arr(mj.geom_size[spheres, 0]),
        cp_pos=arr(mj.site_pos[cp_ids].reshape(-1, 3)),
        ee_pos=arr(mj.site_pos[ee_id]),
        ee_rot=arr(ee_rot),
        name=model_name,
        body_names=body_names,
        body_parent=(-1, *(int(p) for p in mj.body_parentid[1:])),
        joint_names=joint_names,
        joint_body=tuple(int(b) for b in mj.jnt_bodyid),
        joint_is_hinge=tuple(int(t) == _HINGE for t in mj.jnt_type),
        chain=tuple(tuple(bool(v) for v in row) for row in chain),
        sphere_body=tuple(int(mj.geom_bodyid[g]) for g in spheres),
        cp_names=tuple(site_names[i] for i in cp_ids),
        cp_body=tuple(int(mj.site_bodyid[i]) for i in cp_ids),
        ee_body=int(mj.site_bodyid[ee_id]),
    )


def panda(dtype: jnp.dtype | type = jnp.float32) -> RobotModel:
    """The embedded Franka Panda: 7 hinge joints, 59 collision spheres, 7 body control points."""
    return RobotModel.from_mjmodel(panda_mjmodel(), dtype=dtype)
