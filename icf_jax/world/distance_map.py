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
  *mover*, the sphere about its mean point that holds all its points, moving on at the
  cluster's mean velocity, so an agent's prediction sees it where it will be (as the agents see
  primitives move on at constant velocity).

:func:`map_distance` (jitted, at any time) and :func:`map_distance_np` (NumPy, at the frame's
time: the planner's snapshot) give the nearer of the two. Space behind a seen surface counts as
free, as in MoveIt's occupancy maps: a body reaching it must first cross the surface, which
every check at the planner's resolution sees (a collision sphere moves less than its diameter
between two checks); what no camera sees is not there.

One grid per robot (:func:`robot_map_box`: a cube around the base that holds every point the
robot can reach) and one mover per obstacle id, so every frame's map has the same shapes and
nothing recompiles.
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
    dtype=jnp.float32,
) -> DistanceMap:
    """The map of ``points`` [m] (world frame; those outside the grid are ignored) at time
    ``t0`` [s]: see the module docstring. Points with a nonzero velocity are left out of the grid
    and become movers, one per cluster ``labels`` (< ``num_movers``): the sphere about the
    cluster's mean point that holds all its points, at the cluster's mean velocity. With no still
    point inside the grid, every grid value is the grid's diagonal (nothing near)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    moving = np.zeros(len(pts), dtype=bool)
    if velocities is not None:
        moving = np.linalg.norm(np.asarray(velocities, dtype=np.float64), axis=1) > 1e-9
    m_pos, m_vel = np.full((num_movers, 3), 1e3), np.zeros((num_movers, 3))
    m_rad = np.full(num_movers, -np.inf)
    if moving.any():
        if labels is None or num_movers < 1:
            raise ValueError("moving points need cluster labels and num_movers >= 1")
        lab = np.minimum(np.asarray(labels, dtype=np.int64), num_movers - 1)
        vel = np.asarray(velocities, dtype=np.float64)
        for k in np.unique(lab[moving]):
            sel = moving & (lab == k)
            centre = pts[sel].mean(axis=0)
            m_pos[k], m_vel[k] = centre, vel[sel].mean(axis=0)
            m_rad[k] = np.linalg.norm(pts[sel] - centre, axis=1).max()
    values = _grid_values(pts[~moving], np.asarray(origin, dtype=np.float64), cell, dims)
    return DistanceMap(
        values=jnp.asarray(values, dtype),
        mover_pos=jnp.asarray(m_pos, dtype),
        mover_vel=jnp.asarray(m_vel, dtype),
        mover_radius=jnp.asarray(m_rad, dtype),
        t0=jnp.asarray(t0, dtype),
        origin=origin,
        cell=float(cell),
    )


def _grid_values(pts: np.ndarray, o: np.ndarray, cell: float, dims) -> np.ndarray:
    idx = np.floor((pts - o) / cell).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.asarray(dims)), axis=1)
    if not inside.any():
        return np.full(dims, cell * math.sqrt(sum(d * d for d in dims)))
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


def map_distance_np(dm: DistanceMap, x: Float[np.ndarray, "m 3"]) -> Float[np.ndarray, " m"]:
    """:func:`map_distance` at the frame's time in NumPy (float64), for host code such as the
    planner's validity (a snapshot, movers where the frame saw them). A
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
    grid = np.einsum("mc,mc->m", w, corners)
    radius = np.asarray(dm.mover_radius, dtype=np.float64)
    if not np.isfinite(radius).any():
        return grid
    live = np.isfinite(radius)
    centres = np.asarray(dm.mover_pos, dtype=np.float64)[live]
    xs = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    d = np.linalg.norm(xs[:, None] - centres[None], axis=-1) - radius[live][None]
    return np.minimum(grid, d.min(axis=1))
