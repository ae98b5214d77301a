"""`DistanceMap`: what the robot knows of obstacles it sees only through cameras — a distance
grid of the sensed cloud, shared by the global planner's validity check and the agents'
clearance cost (so that, with a sensor, no part of the system reads the scene's primitives; the
MuJoCo judge alone does).

The sensed obstacles are the *occupied voxels*: the cells of a uniform grid (side ``cell`` [m])
that hold at least one sensed point. ``values[c]`` is the distance [m] from cell c's centre to
the nearest occupied cell, taken as the exact Euclidean distance between the two centres
(SciPy's ``distance_transform_edt``) minus half a cell: the distance to that voxel's face along
an axis, within 0.37 cell of the true voxel distance on a diagonal; an occupied cell holds
-cell/2. A query interpolates trilinearly between cell centres (:func:`map_distance`, jitted;
:func:`map_distance_np`, its NumPy twin for the planner's worker) and clamps to the grid's
border outside it. Space behind a seen surface counts as free: a body reaching it must first
cross the surface's voxels, which every check at the planner's resolution sees (a collision
sphere moves less than its diameter between two checks).

One grid per robot (:func:`robot_map_box`: a cube around the base that holds every point the
robot can reach), so every frame's map has the same shape and nothing recompiles.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from scipy import ndimage

from .._pytree import PyTree, static
from ..robot.model import RobotModel
from .neighbours import reach_bound

# m: about a camera's point spacing (1-3 cm at 0.5-1.5 m for 64 x 48 px over 58 deg); the
# Panda's grid is then 99**3 cells, one map in 0.16 s on 2 CPU cores (0.30 s at 2.5 cm)
MAP_CELL = 0.03


class DistanceMap(PyTree):
    """Distances [m] at cell centres; cell (i, j, k) has its centre at
    ``origin + (i + 0.5, j + 0.5, k + 0.5) * cell``."""

    values: Float[Array, "nx ny nz"]
    origin: tuple[float, float, float] = static()
    cell: float = static()


def robot_map_box(
    model: RobotModel, cell: float = MAP_CELL
) -> tuple[tuple[float, float, float], tuple[int, int, int]]:
    """Origin [m] and cell counts of the cube of half side :func:`reach_bound` (plus a cell)
    around the world origin: every collision sphere of ``model`` lies inside it."""
    if not (math.isfinite(cell) and cell > 0):
        raise ValueError(f"map cell = {cell}; expected a positive length [m]")
    half = reach_bound(model) + cell
    n = math.ceil(2 * half / cell)
    o = -n * cell / 2
    return (o, o, o), (n, n, n)


def build_distance_map(
    points: Float[np.ndarray, "m 3"],
    origin: tuple[float, float, float],
    cell: float,
    dims: tuple[int, int, int],
    dtype=jnp.float32,
) -> DistanceMap:
    """The map of ``points`` [m] (world frame; those outside the grid are ignored): see the
    module docstring. With no point inside, every value is the grid's diagonal (nothing near)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(origin, dtype=np.float64)
    idx = np.floor((pts - o) / cell).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.asarray(dims)), axis=1)
    if not inside.any():
        values = np.full(dims, cell * math.sqrt(sum(d * d for d in dims)))
        return DistanceMap(values=jnp.asarray(values, dtype), origin=origin, cell=float(cell))
    flat = np.ravel_multi_index(tuple(idx[inside].T), dims)
    # each occupied cell's representative: the mean of its points
    count = np.bincount(flat, minlength=math.prod(dims)).astype(np.float64)
    rep = np.stack(
        [np.bincount(flat, pts[inside, a], minlength=len(count)) for a in range(3)], axis=-1
    )
    occupied = count > 0
    rep[occupied] = rep[occupied] / count[occupied, None]
    free = ~occupied.reshape(dims)
    nearest = ndimage.distance_transform_edt(free, return_distances=False, return_indices=True)
    nearest_flat = np.ravel_multi_index(tuple(nearest), dims).reshape(-1)
    centres = [o[a] + (np.arange(dims[a]) + 0.5) * cell for a in range(3)]
    grid = np.stack(np.meshgrid(*centres, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.linalg.norm(grid - rep[nearest_flat], axis=-1).reshape(dims)
    return DistanceMap(values=jnp.asarray(values, dtype), origin=origin, cell=float(cell))


def _corners(values_shape, origin, cell, x, xp):
    """Lower corner indices (m, 3) and trilinear weights (m, 3) of queries ``x`` (m, 3)."""
    n = xp.asarray(values_shape)
    u = (x - xp.asarray(origin, dtype=x.dtype)) / cell - 0.5
    i0 = xp.clip(xp.floor(u), 0, n - 2).astype(xp.int32)
    f = xp.clip(u - i0, 0.0, 1.0)
    return i0, f


def map_distance(dm: DistanceMap, x: Float[Array, "m 3"]) -> Float[Array, " m"]:
    """Trilinear distance [m] of the map at points ``x`` [m] (clamped to the grid's border)."""
    v = dm.values
    i0, f = _corners(v.shape, dm.origin, dm.cell, x, jnp)
    out = jnp.zeros(x.shape[0], v.dtype)
    for corner in range(8):
        bit = jnp.asarray([(corner >> a) & 1 for a in range(3)], jnp.int32)
        w = jnp.prod(jnp.where(bit == 1, f, 1.0 - f), axis=-1)
        i = i0 + bit
        out = out + w * v[i[:, 0], i[:, 1], i[:, 2]]
    return out


def map_distance_np(dm: DistanceMap, x: Float[np.ndarray, "m 3"]) -> Float[np.ndarray, " m"]:
    """:func:`map_distance` in NumPy (float64), for host code such as the planner's validity. A
    validity check queries ~60 points, so per-call overhead is its cost: the weights of the 8
    corners as one outer product and the corners as one gather through flat indices."""
    v = np.asarray(dm.values, dtype=np.float64)
    n = np.array(v.shape)
    u = (np.asarray(x, dtype=np.float64).reshape(-1, 3) - dm.origin) / dm.cell - 0.5
    i0 = np.minimum(np.maximum(np.floor(u), 0), n - 2)
    f = np.minimum(np.maximum(u - i0, 0.0), 1.0)
    g = np.stack([1.0 - f, f], axis=1)  # (m, 2, 3): weight of the lower / upper corner per axis
    w = (g[:, :, None, None, 0] * g[:, None, :, None, 1] * g[:, None, None, :, 2]).reshape(-1, 8)
    s0, s1 = n[1] * n[2], n[2]
    base = i0 @ np.array([s0, s1, 1.0])
    offsets = np.array([a * s0 + b * s1 + c for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    corners = v.reshape(-1)[base.astype(np.int64)[:, None] + offsets]  # (m, 8)
    return np.einsum("mc,mc->m", w, corners)
