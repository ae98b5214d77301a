"""`DistanceMap`: what the robot knows of obstacles it sees only through cameras, shared by the
global planner's validity check and the agents' clearance cost (so that, with a sensor, no part
of the system reads the scene's primitives; the MuJoCo judge alone does).

- **Still points** (zero velocity) fill a uniform grid (side ``cell`` [m]): a cell holding at
  least one point is *occupied*, its representative the mean of its points. ``values[c]`` is
  the distance [m] from cell c's centre to the representative of the occupied cell nearest to
  it (SciPy's exact ``distance_transform_edt`` finds that cell): within a cell's size of the
  distance to the nearest point, exact for a plane. A query interpolates trilinearly between
  cell centres and clamps to the grid's border outside it.
- **Moving points** (a cluster with a velocity) are kept out of the grid: each cluster becomes a
  *mover*, the sphere about its centre (the least-squares sphere through its points: a camera
  sees one side of a body) that holds all its points, moving on at the cluster's mean velocity,
  so an agent's prediction sees it where it will be (as the agents see primitives move on at
  constant velocity).

- **Shadows**: a camera sees a body's near side only. Given the rays (:class:`Rays`), the cells
  up to ``shadow`` [m] behind each still hit along its ray are occupied too (represented by
  their centres), unless some ray passed through them (the cells a ray crosses before its hit,
  or along its whole range when it hits nothing): what one camera cannot see behind a surface
  but another sees free is free; what no camera sees within ``shadow`` of a surface is not.
  Without shadows the map was optimistic by more than 1 cm in 83-86 % of the configurations
  within 10 cm of the obstacles of the paper-scale static1, static2 and complex (the wall's
  hidden robot-side face, the ball's far side), with them in 24-32 % (and pessimistic by more
  than 5 cm in 15-22 %; 1,500 random configurations per scene, 2026-12-19,
  ``scripts/camera_map_check.py``). Farther behind or
  out of every view, space counts as free, as in MoveIt's occupancy maps.

:func:`map_distance` (jitted, at any time) and its NumPy twin for the planner's worker
(:func:`icf_jax.global_planning.validity.map_distance_np`, at the frame's time: the planner's
snapshot) give the nearer of the two.

One grid per robot (:func:`robot_map_box`: a cube around the base that holds every point the
robot can reach) and one mover per obstacle id, so every frame's map has the same shapes and
nothing recompiles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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
# m behind a seen surface, along the camera's ray, that counts as occupied where no ray passed:
# at least the size of the paper-scale scenes' objects seen from one side (a 30 cm ball, a
# 16 cm deep box)
SHADOW = 0.3


class DistanceMap(PyTree):
    """Distances [m] at cell centres of the still points (cell (i, j, k) has its centre at
    ``origin + (i + 0.5, j + 0.5, k + 0.5) * cell``), and the moving clusters as spheres moving
    at constant velocity: at time t a mover is the ball of ``mover_radius`` about
    ``mover_pos + mover_vel (t - t0)`` (padding: radius -inf)."""

    values: Float[Array, "nx ny nz"]
    mover_pos: Float[Array, "k 3"]  # [m] at t0
    mover_vel: Float[Array, "k 3"]  # [m/s]
    mover_radius: Float[Array, " k"]  # [m]
    t0: Float[Array, ""]  # [s] the frame's time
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
    *,
    velocities: Float[np.ndarray, "m 3"] | None = None,
    labels: np.ndarray | None = None,
    num_movers: int = 0,
    t0: float = 0.0,
    rays: Rays | None = None,
    shadow: float = SHADOW,
    dtype=jnp.float32,
) -> DistanceMap:
    """The map of ``points`` [m] (world frame; those outside the grid are ignored) at time
    ``t0`` [s]: see the module docstring. Points with a nonzero velocity are left out of the grid
    and become movers, one per cluster ``labels`` (< ``num_movers``): the sphere about the
    cluster's mean point that holds all its points, at the cluster's mean velocity. With no still
    point inside the grid, every grid value is the grid's diagonal (nothing near).

    ``rays``: where the points were seen from, for the shadows (module docstring): the grid
    cells up to ``shadow`` [m] behind each still hit along its ray are occupied too, unless a
    ray passed through them."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    moving = np.zeros(len(pts), dtype=bool)
    if velocities is not None:
        moving = np.linalg.norm(np.asarray(velocities, dtype=np.float64), axis=1) > 1e-9
    m_pos, m_vel = np.full((num_movers, 3), 1e3), np.zeros((num_movers, 3))
    m_rad = np.full(num_movers, -np.inf)
    o = np.asarray(origin, dtype=np.float64)
    still = ~moving
    extra = None
    if rays is not None and shadow > 0:
        extra = _shadow_cells(rays, pts, still, o, cell, dims, shadow)
    if moving.any():
        if labels is None or num_movers < 1:
            raise ValueError("moving points need cluster labels and num_movers >= 1")
        lab = np.minimum(np.asarray(labels, dtype=np.int64), num_movers - 1)
        vel = np.asarray(velocities, dtype=np.float64)
        for k in np.unique(lab[moving]):
            sel = moving & (lab == k)
            centre = _centre(pts[sel])
            m_pos[k], m_vel[k] = centre, vel[sel].mean(axis=0)
            m_rad[k] = np.linalg.norm(pts[sel] - centre, axis=1).max()
    values = _grid_values(pts[still], o, cell, dims, extra)
    return DistanceMap(
        values=jnp.asarray(values, dtype),
        mover_pos=jnp.asarray(m_pos, dtype),
        mover_vel=jnp.asarray(m_vel, dtype),
        mover_radius=jnp.asarray(m_rad, dtype),
        t0=jnp.asarray(t0, dtype),
        origin=origin,
        cell=float(cell),
    )


class Rays(NamedTuple):
    """Where a frame's points were seen from: each point's camera position, and the rays that
    hit nothing (origin, unit direction, length = the camera's range) [m]."""

    point_origin: Float[np.ndarray, "m 3"]
    miss_origin: Float[np.ndarray, "k 3"]
    miss_direction: Float[np.ndarray, "k 3"]
    miss_length: Float[np.ndarray, " k"]


def _inside(x: np.ndarray, o: np.ndarray, cell: float, dims) -> tuple[np.ndarray, np.ndarray]:
    """Which points ``x`` lie in the grid, and the flat indices of their cells."""
    idx = np.floor((x - o) / cell).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.asarray(dims)), axis=1)
    return inside, np.ravel_multi_index(tuple(idx[inside].T), dims)


def _cells(x: np.ndarray, o: np.ndarray, cell: float, dims) -> np.ndarray:
    """Flat indices of the grid cells holding the points ``x`` (those inside the grid)."""
    return _inside(x, o, cell, dims)[1]


def _along(origin, direction, start, stop, step) -> np.ndarray:
    """Samples ``step`` apart along each ray from ``start`` to ``stop`` [m] (rows may differ in
    length; the padding samples repeat the ray's last one)."""
    n = max(1, int(np.ceil(np.max(stop - start, initial=0.0) / step)) + 1)
    s = start[:, None] + step * np.arange(n)[None]
    s = np.minimum(s, np.maximum(stop, start)[:, None])
    return (origin[:, None] + s[..., None] * direction[:, None]).reshape(-1, 3)


def _centre(pts: np.ndarray) -> np.ndarray:
    """A moving cluster's centre [m]: the least-squares sphere through its points (a camera sees
    one side of a body, whose mean point lies toward the camera; the fitted centre lies inside,
    exact for a ball), or the mean point where the fit is degenerate (a flat patch: a centre
    farther from the mean than the cluster is wide)."""
    mean = pts.mean(axis=0)
    if len(pts) < 4:
        return mean
    a = np.column_stack([2 * (pts - mean), np.ones(len(pts))])
    b = np.sum((pts - mean) ** 2, axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    width = np.linalg.norm(pts - mean, axis=1).max()
    return mean + sol[:3] if np.linalg.norm(sol[:3]) <= width else mean


def _shadow_cells(
    rays: Rays, pts: np.ndarray, still: np.ndarray, o: np.ndarray, cell: float, dims, shadow: float
) -> np.ndarray:
    """Flat indices of the cells up to ``shadow`` behind the ``still`` points along their rays
    (sampled every half cell) that no ray passed through; every ray (moving hits and misses too)
    carves free space."""
    step = cell / 2
    v = pts - rays.point_origin
    r = np.linalg.norm(v, axis=1)
    d = v / np.maximum(r, 1e-12)[:, None]
    seen = np.zeros(math.prod(dims), dtype=bool)  # passed through by a ray: free
    hits = _along(rays.point_origin, d, np.zeros_like(r), np.maximum(r - cell, 0.0), step)
    seen[_cells(hits, o, cell, dims)] = True
    if len(rays.miss_length):
        m = rays.miss_direction
        misses = _along(rays.miss_origin, m, np.zeros(len(m)), rays.miss_length, step)
        seen[_cells(misses, o, cell, dims)] = True
    k = max(1, math.ceil(shadow / step))
    behind = pts[still, None] + (step * np.arange(1, k + 1))[None, :, None] * d[still, None]
    cells = np.unique(_cells(behind.reshape(-1, 3), o, cell, dims))
    return cells[~seen[cells]]


def _grid_values(
    pts: np.ndarray, o: np.ndarray, cell: float, dims, extra: np.ndarray | None = None
) -> np.ndarray:
    inside, flat = _inside(pts, o, cell, dims)
    if not len(flat) and (extra is None or not len(extra)):
        return np.full(dims, cell * math.sqrt(sum(d * d for d in dims)))
    # each occupied cell's representative: the mean of its points
    count = np.bincount(flat, minlength=math.prod(dims)).astype(np.float64)
    rep = np.stack(
        [np.bincount(flat, pts[inside, a], minlength=len(count)) for a in range(3)], axis=-1
    )
    occupied = count > 0
    rep[occupied] = rep[occupied] / count[occupied, None]
    centres = [o[a] + (np.arange(dims[a]) + 0.5) * cell for a in range(3)]
    grid = np.stack(np.meshgrid(*centres, indexing="ij"), axis=-1).reshape(-1, 3)
    if extra is not None and len(extra):  # shadow cells: represented by their centres
        fill = extra[~occupied[extra]]
        rep[fill] = grid[fill]
        occupied[fill] = True
    free = ~occupied.reshape(dims)
    nearest = ndimage.distance_transform_edt(free, return_distances=False, return_indices=True)
    nearest_flat = np.ravel_multi_index(tuple(nearest), dims).reshape(-1)
    return np.linalg.norm(grid - rep[nearest_flat], axis=-1).reshape(dims)


def _corners(values_shape, origin, cell, x, xp):
    """Lower corner indices (m, 3) and trilinear weights (m, 3) of queries ``x`` (m, 3)."""
    n = xp.asarray(values_shape)
    u = (x - xp.asarray(origin, dtype=x.dtype)) / cell - 0.5
    i0 = xp.clip(xp.floor(u), 0, n - 2).astype(xp.int32)
    f = xp.clip(u - i0, 0.0, 1.0)
    return i0, f


def map_distance(
    dm: DistanceMap, x: Float[Array, "m 3"], t: Float[Array, ""] | None = None
) -> Float[Array, " m"]:
    """Distance [m] of points ``x`` [m] to the map at time ``t`` [s] (default: the frame's): the
    grid's trilinear value (clamped to its border), or a mover's, whichever is nearer."""
    grid = _trilinear(dm, x)
    if dm.mover_radius.shape[0] == 0:
        return grid
    dt = jnp.zeros((), x.dtype) if t is None else t - dm.t0
    centres = dm.mover_pos + dt * dm.mover_vel
    d = jnp.linalg.norm(x[:, None, :] - centres[None], axis=-1) - dm.mover_radius[None]
    return jnp.minimum(grid, jnp.min(d, axis=1))


def _trilinear(dm: DistanceMap, x: Float[Array, "m 3"]) -> Float[Array, " m"]:
    v = dm.values
    i0, f = _corners(v.shape, dm.origin, dm.cell, x, jnp)
    out = jnp.zeros(x.shape[0], v.dtype)
    for corner in range(8):
        bit = jnp.asarray([(corner >> a) & 1 for a in range(3)], jnp.int32)
        w = jnp.prod(jnp.where(bit == 1, f, 1.0 - f), axis=-1)
        i = i0 + bit
        out = out + w * v[i[:, 0], i[:, 1], i[:, 2]]
    return out
