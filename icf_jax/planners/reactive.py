"""The reactive methods (no prediction), all from the same parts and the same attraction.

- ``apf``: Khatib's artificial potential field on the end effector and the body control points.
- ``cf``: Ataka's circular fields; field vectors from the velocity heuristic, per point, online.
- ``cf-fixed``: the reactive part of CFP/ICF: field vectors fixed for the run, here set once at
  the start by the goal heuristic for every (control point, obstacle) pair.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..control import ControlParams, control_command, make_params
from ..fields.heuristics import goal_heuristic
from ..robot.kinematics import forward_kinematics
from ..world.cloud import PointCloud
from ..world.neighbours import CloudIndex
from ..world.scene import World, scene_cloud

REACTIVE_METHODS = {
    "apf": "Khatib's artificial potential field (repulsion from each obstacle's closest point)",
    "cf": "Ataka's circular fields, field vectors from the velocity heuristic (no prediction)",
    "cf-fixed": "circular fields with field vectors fixed at the start by the goal heuristic",
}


def reactive_params(world: World, q_start, method: str, **overrides: float) -> ControlParams:
    """Parameters of a reactive method for this world (field vectors for ``cf-fixed``)."""
    if method not in REACTIVE_METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {sorted(REACTIVE_METHODS)}")
    model = world.model
    params = make_params(model, world.obstacles.capacity, method, **overrides)
    if method != "cf-fixed":
        return params
    cloud = scene_cloud(world, jnp.zeros((), world.model.dtype))
    kin = forward_kinematics(model, jnp.asarray(q_start, model.dtype))
    goal_dir = world.goal_pos - kin.ee_pos
    points = jnp.concatenate([kin.ee_pos[None], kin.cp_pos])
    field = jax.vmap(lambda x: goal_heuristic(cloud, x, goal_dir, world.obstacles.capacity))(points)
    return params.replace(field=field.astype(model.dtype))


class Controller:
    """A real-robot controller at the NumPy boundary: validates its inputs, returns commands.

    ``command(q, dq, cloud)`` returns the joint velocity command [rad/s] for joint positions
    ``q`` and velocities ``dq`` (num_joints,) and a :class:`PointCloud`; it raises ``ValueError``
    naming the bad input (wrong shape, NaN/inf) instead of ever returning a non-finite command.
    """

    def __init__(self, model, params: ControlParams, goal_pos, goal_rot):
        self.model = model
        self.params = params
        self.goal_pos = _finite(goal_pos, (3,), "goal position [m]")
        goal_rot = _finite(goal_rot, (3, 3), "goal rotation")
        if not np.allclose(goal_rot @ goal_rot.T, np.eye(3), atol=1e-4):
            raise ValueError("goal rotation is not a rotation matrix (R R^T != I)")
        self.goal_rot = goal_rot
        self._fn = jax.jit(control_command)

    def command(
        self, q, dq, cloud: PointCloud, fallback: bool = False, index: CloudIndex | None = None
    ) -> np.ndarray:
        """The command; with ``index`` (``build_index(cloud, spec)`` of this same cloud, built
        when the cloud changes) each control point sees only the points near it."""
        n = self.model.num_joints
        if index is not None:
            if index.order.shape[0] != cloud.points.shape[0]:
                raise ValueError(
                    f"index of a cloud of {index.order.shape[0]} points given with a cloud of "
                    f"{cloud.points.shape[0]}; build it from this cloud (build_index)"
                )
            reach = max(float(self.params.d_range), float(self.params.apf_rho_0))
            if reach > index.spec.radius:
                raise ValueError(
                    f"the index radius {index.spec.radius} m is below the controller's range "
                    f"{reach} m (d_range, apf_rho_0); build the grid with radius >= {reach}"
                )
        q = _finite(q, (n,), "joint positions q [rad]")
        dq = _finite(dq, (n,), "joint velocities dq [rad/s]")
        cap = cloud.points.shape[0] if cloud.points.ndim == 2 else -1
        for name in ("points", "normals", "velocities"):
            arr = np.asarray(getattr(cloud, name))
            if arr.shape != (cap, 3):
                raise ValueError(f"cloud {name} must have shape (n, 3), got {arr.shape}")
            bad = ~np.all(np.isfinite(arr), axis=1) & np.asarray(cloud.valid)
            if bad.any():
                rows = np.flatnonzero(bad)[:10].tolist()
                raise ValueError(f"cloud {name} contain NaN/inf at valid points {rows}")
        dtype = self.model.dtype
        cmd = self._fn(
            self.params,
            self.model,
            jnp.asarray(q, dtype),
            jnp.asarray(dq, dtype),
            cloud,
            jnp.asarray(self.goal_pos, dtype),
            jnp.asarray(self.goal_rot, dtype),
            jnp.asarray(float(fallback), dtype),
            index,
        )
        out = np.asarray(cmd.dq, dtype=np.float64)
        if not np.all(np.isfinite(out)):  # unreachable for finite inputs; never pass NaN on
            raise FloatingPointError(f"non-finite command {out.tolist()} for q={q.tolist()}")
        return out


def _finite(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contains NaN/inf: {arr.tolist()}")
    return arr
