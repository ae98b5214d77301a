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
from ..world.cloud import PointCloud, empty_cloud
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

    The model, the parameters and the goal are closed over by one jitted function per controller
    (setting ``params`` recompiles), so a call passes only q, dq, the cloud and the switch.
    A cloud is checked once, when a new cloud object arrives (one jitted pass over it; clouds are
    immutable, so the same object needs no second look); the host-side search that names the
    bad rows runs only when that check fails; the command itself is checked on the host.
    """

    def __init__(self, model, params: ControlParams, goal_pos, goal_rot):
        self.model = model
        self.goal_pos = _finite(goal_pos, (3,), "goal position [m]")
        goal_rot = _finite(goal_rot, (3, 3), "goal rotation")
        if not np.allclose(goal_rot @ goal_rot.T, np.eye(3), atol=1e-4):
            raise ValueError("goal rotation is not a rotation matrix (R R^T != I)")
        self.goal_rot = goal_rot
        self._np_dtype = np.dtype(model.dtype)
        self._checked_cloud: PointCloud | None = None
        self._clean_cloud: PointCloud | None = None
        self.params = params

    @property
    def params(self) -> ControlParams:
        return self._params

    @params.setter
    def params(self, params: ControlParams) -> None:
        self._params = params
        self._reach = max(float(params.d_range), float(params.apf_rho_0))
        model, dtype = self.model, self.model.dtype
        goal_pos, goal_rot = jnp.asarray(self.goal_pos, dtype), jnp.asarray(self.goal_rot, dtype)

        def command(q, dq, cloud, index, fallback: bool):
            fb = jnp.asarray(1.0 if fallback else 0.0, dtype)
            cmd = control_command(params, model, q, dq, cloud, goal_pos, goal_rot, fb, index)
            return cmd.dq

        # the fallback switch is static: two compilations, and the unused forces folded away
        self._fn = jax.jit(command, static_argnums=4)

    def command(
        self, q, dq, cloud: PointCloud, fallback: bool = False, index: CloudIndex | None = None
    ) -> np.ndarray:
        """The command; with ``index`` (``build_index(cloud, spec)`` of this same cloud, built
        when the cloud changes) each control point sees only the points near it."""
        n = self.model.num_joints
        q = _vector(q, n, "joint positions q [rad]", self._np_dtype)
        dq = _vector(dq, n, "joint velocities dq [rad/s]", self._np_dtype)
        if not isinstance(cloud, PointCloud):
            raise ValueError(f"cloud: expected a PointCloud, got {type(cloud).__name__}")
        cap = cloud.points.shape[0] if cloud.points.ndim == 2 else -1
        for name in ("points", "normals", "velocities"):
            arr = getattr(cloud, name)
            if arr.shape != (cap, 3):
                raise ValueError(f"cloud {name} must have shape (n, 3), got {arr.shape}")
            if not jnp.issubdtype(arr.dtype, jnp.floating):
                raise ValueError(f"cloud {name}: expected floats, got dtype {arr.dtype}")
        if cloud.valid.shape != (cap,) or cloud.obstacle_id.shape != (cap,):
            raise ValueError(
                f"cloud valid and obstacle_id must have shape ({cap},), got "
                f"{cloud.valid.shape} and {cloud.obstacle_id.shape}"
            )
        if cloud.valid.dtype != jnp.bool_:
            raise ValueError(f"cloud valid: expected a bool mask, got dtype {cloud.valid.dtype}")
        if not jnp.issubdtype(cloud.obstacle_id.dtype, jnp.integer):
            raise ValueError(
                f"cloud obstacle_id: expected integers, got dtype {cloud.obstacle_id.dtype}"
            )
        if cap == 0 and index is not None:
            raise ValueError("index given with an empty cloud (0 points); pass index=None")
        if index is not None:
            if index.order.shape[0] != cap:
                raise ValueError(
                    f"index of a cloud of {index.order.shape[0]} points given with a cloud of "
                    f"{cap}; build it from this cloud (build_index)"
                )
            if self._reach > index.spec.radius:
                raise ValueError(
                    f"the index radius {index.spec.radius} m is below the controller's range "
                    f"{self._reach} m (d_range, apf_rho_0); build the grid with radius >= "
                    f"{self._reach}"
                )
        if cloud is not self._checked_cloud:
            if cap == 0:  # nothing sensed: one masked-out point keeps the shapes non-empty
                self._clean_cloud = empty_cloud(1, dtype=self.model.dtype).replace(
                    rigid=cloud.rigid, still=cloud.still
                )
            else:
                flags = np.asarray(_cloud_flags(cloud))
                if flags[:3].any():
                    _raise_for(cloud, flags)
                # NaN/inf at masked-out points are allowed (e.g. a depth image's holes): zeroed
                # once per cloud, so that no 0 x NaN reaches the forces
                self._clean_cloud = _zero_masked(cloud) if flags[3] else cloud
            self._checked_cloud = cloud  # held, so its identity cannot be reused
        # one transfer: the command (a second output, a flag, cost ~0.04 ms more per call)
        out = self._fn(q, dq, self._clean_cloud, index, bool(fallback))
        out = np.asarray(out, dtype=np.float64)
        if not np.isfinite(out).all():  # unreachable for finite inputs; never pass NaN on
            raise FloatingPointError(f"non-finite command for q={q.tolist()}, dq={dq.tolist()}")
        return out


_CLOUD_FIELDS = ("points", "normals", "velocities")


@jax.jit
def _cloud_flags(cloud: PointCloud) -> jax.Array:
    """Per field of ``cloud``: whether a valid point has a NaN/inf component; then whether any
    masked-out point has one."""
    valid = cloud.valid[:, None]
    bad = [~jnp.isfinite(getattr(cloud, f)) for f in _CLOUD_FIELDS]
    masked = jnp.any(jnp.stack([jnp.any(b & ~valid) for b in bad]))
    return jnp.stack([jnp.any(b & valid) for b in bad] + [masked])


@jax.jit
def _zero_masked(cloud: PointCloud) -> PointCloud:
    keep = cloud.valid[:, None]
    return cloud.replace(
        **{
            f: jnp.where(keep, getattr(cloud, f), 0.0).astype(getattr(cloud, f).dtype)
            for f in _CLOUD_FIELDS
        }  # fmt: skip
    )


def _raise_for(cloud: PointCloud, flags: np.ndarray) -> None:
    """The error for a flagged cloud, naming the bad field and rows (host-side search)."""
    name = _CLOUD_FIELDS[int(np.flatnonzero(flags)[0])]
    arr = np.asarray(getattr(cloud, name))
    bad = ~np.all(np.isfinite(arr), axis=1) & np.asarray(cloud.valid)
    rows = np.flatnonzero(bad)[:10].tolist()
    raise ValueError(f"cloud {name} contain NaN/inf at valid points {rows}")


def _vector(value, n: int, what: str, dtype: np.dtype) -> np.ndarray:
    """``value`` as a finite float vector of length n (one line naming it otherwise)."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{what}: expected shape ({n},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} contains NaN/inf: {np.asarray(value).tolist()}")
    return arr


def _finite(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contains NaN/inf: {arr.tolist()}")
    return arr
