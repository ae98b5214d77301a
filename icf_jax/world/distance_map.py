"""`DistanceMap`: what the robot knows of obstacles it sees only through cameras, shared by the
global planner's validity check and the agents' clearance cost (so that, with a sensor, no part
of the system reads the scene's primitives; the MuJoCo judge alone does).

- **Still points** (zero velocity) fill a uniform grid (side ``cell`` [m]). Each cell holds a
  point of the map nearest to its centre (``near``): exactly (a k-d tree) for the cells within
  :data:`EXACT_BAND` of the points, beyond it the mean point of the nearest occupied cell
  (SciPy's exact ``distance_transform_edt``). A query reads the 8 surrounding cells' tangent
  planes, grouped into convex pieces of surface
  (:func:`~icf_jax.world.map_lookup.block_estimate`: exact for a plane and beside a box's edge,
  never above the distance to those cells' points), and clamps to the grid's border outside it.
  (Interpolating per-cell distances instead, the first version, overestimated them near edges,
  where the distance is convex; the lowest plane, the second, underestimated them there.)
- **Moving points** (a cluster with a velocity) are kept out of the grid: each cluster becomes a
  *mover* moving on at the cluster's mean velocity, so an agent's prediction sees it where it
  will be (as the agents see primitives move on at constant velocity). A mover is the smaller
  (by volume) of two bodies that hold the cluster's points: the sphere about the least-squares
  sphere's centre through them (a camera sees one side of a body: exact for a ball), and the
  axis-aligned box of the points and of their shadows within that sphere (the same shadow test
  as below: exact for an upright box seen from two sides). (The sphere alone, the first
  version, swelled dynamic2's 10 x 16 x 16 cm sliding box to a 12.4 cm radius, so its goal,
  3.8 cm from the box, lay inside it, and every prediction toward the goal collided: measured.)

- **Shadows**: a camera sees a body's near side only. Given the cameras' depth images
  (:class:`View`), samples every half cell up to ``shadow`` [m] behind each still hit along its
  ray are occupied too (as points of the map), unless some view saw them free
  (:func:`seen_free`: 1 cm nearer than the four pixels around the sample's projection): what one
  camera cannot see behind a surface but another sees free is free; what no camera sees within
  ``shadow`` of a surface is not. Against the truth (1,500 random configurations per scene,
  those 0-10 cm from an obstacle, ``scripts/camera_map_check.py``, 2026-12-19, 160 x 120 px):
  optimistic by more than 1 cm in none of the paper-scale static1, static2, dynamic2 and
  complex; without shadows in 61-98 % (hidden faces). Freeing every cell that any ray crossed
  instead (the first version) freed the cells a hidden face lies in whenever a ray grazed it.
  Farther behind or out of every view, space counts as free, as in MoveIt's occupancy maps.

:func:`map_distance` (jitted, at any time) and its NumPy twin for the planner's worker
(:func:`icf_jax.global_planning.validity.map_distance_np`, at the frame's time: the planner's
snapshot) give the nearer of the two.

One grid per robot (:func:`robot_map_box`: a cube around the base that holds every point the
robot can reach) and one mover per obstacle id, so every frame's map has the same shapes and
nothing recompiles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from scipy import ndimage
from scipy.spatial import cKDTree

from .._pytree import PyTree, static
from ..robot.model import RobotModel
from .map_lookup import CORNERS, block_estimate, corner_cells, mover_distance
from .neighbours import reach_bound

# m: the Panda's grid is then 99**3 cells, a frame with its map in 0.13-0.25 s on 2 CPU cores
# (the cameras' points, 160 x 120 px over 58 deg, are ~1 cm apart at 1.2 m: each cell keeps its
# nearest one)
MAP_CELL = 0.03
# m: cells nearer than this to a seen point hold their exactly nearest point (farther ones a
# cell's mean point): the distances the robot's spheres need (radii 1-8 cm, the pre-planner's
# margin, the agents' clearance cost) are exact to the points there
EXACT_BAND = 0.15
# m behind a seen surface, along the camera's ray, that counts as occupied where no view saw
# it free: at least the size of the paper-scale scenes' objects seen from one side (a 30 cm ball, a
# 16 cm deep box)
SHADOW = 0.3


class DistanceMap(PyTree):
    """Each cell's nearest point of the still points and shadows (cell (i, j, k) has its centre
    at ``origin + (i + 0.5, j + 0.5, k + 0.5) * cell``), and the moving clusters as spheres or
    boxes moving at constant velocity: at time t a mover is the set within ``mover_radius`` of
    the axis-aligned box of half sides ``mover_half`` about ``mover_pos + mover_vel (t - t0)``
    (a sphere: half sides 0; a box: radius 0; padding: radius -inf)."""

    near: Float[Array, "nx ny nz 3"]  # [m] a point of the map nearest to each cell's centre
    mover_pos: Float[Array, "k 3"]  # [m] at t0
    mover_vel: Float[Array, "k 3"]  # [m/s]
    mover_half: Float[Array, "k 3"]  # [m]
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
    views: Sequence[View] = (),
    seen_by: np.ndarray | None = None,
    shadow: float = SHADOW,
    dtype=jnp.float32,
) -> DistanceMap:
    """The map of ``points`` [m] (world frame; those outside the grid are ignored) at time
    ``t0`` [s]: see the module docstring. Points with a nonzero velocity are left out of the grid
    and become movers, one per cluster ``labels`` (< ``num_movers``): a sphere or a box that holds
    the cluster's points (module docstring; without ``views``, no shadows: spheres only), at the
    cluster's mean velocity. With no still point inside the grid, every cell holds a point far
    beyond the grid (nothing near).

    ``views``: the cameras' depth images, and ``seen_by`` the view that saw each point, for the
    shadows (module docstring): space up to ``shadow`` [m] behind each still hit along its ray
    is occupied too, unless a view saw it free."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    moving = np.zeros(len(pts), dtype=bool)
    if velocities is not None:
        moving = np.linalg.norm(np.asarray(velocities, dtype=np.float64), axis=1) > 1e-9
    m_pos, m_vel = np.full((num_movers, 3), 1e3), np.zeros((num_movers, 3))
    m_half, m_rad = np.zeros((num_movers, 3)), np.full(num_movers, -np.inf)
    o = np.asarray(origin, dtype=np.float64)
    still = ~moving
    extra = None
    shadows = bool(views) and shadow > 0
    if shadows:
        if seen_by is None or len(seen_by) != len(pts):
            raise ValueError("shadows need seen_by: the view index of every point")
        by = np.asarray(seen_by, dtype=np.int64)
        extra = _shadow_samples(views, by[still], pts[still], cell, shadow)
    if moving.any():
        if labels is None or num_movers < 1:
            raise ValueError("moving points need cluster labels and num_movers >= 1")
        lab = np.minimum(np.asarray(labels, dtype=np.int64), num_movers - 1)
        vel = np.asarray(velocities, dtype=np.float64)
        for k in np.unique(lab[moving]):
            sel = moving & (lab == k)
            behind = _shadow_samples(views, by[sel], pts[sel], cell, shadow) if shadows else None
            m_pos[k], m_half[k], m_rad[k] = _mover(pts[sel], behind)
            m_vel[k] = vel[sel].mean(axis=0)
    near = _nearest_points(pts[still], o, cell, dims, extra)
    return DistanceMap(
        near=jnp.asarray(near, dtype),
        mover_pos=jnp.asarray(m_pos, dtype),
        mover_vel=jnp.asarray(m_vel, dtype),
        mover_half=jnp.asarray(m_half, dtype),
        mover_radius=jnp.asarray(m_rad, dtype),
        t0=jnp.asarray(t0, dtype),
        origin=origin,
        cell=float(cell),
    )


class View(NamedTuple):
    """One camera's depth image, for the shadows' free-space test: the camera's position [m],
    its axes (3 x 3, columns image right, image down, forward), the tangents of its half fields
    of view (horizontal, vertical), and the measured range [m] along each pixel's ray (height x
    width, row-major from the top left; the camera's range where the ray hit nothing)."""

    pos: Float[np.ndarray, " 3"]
    axes: Float[np.ndarray, "3 3"]
    tan_half: tuple[float, float]
    depth: Float[np.ndarray, "h w"]


# m: a shadow sample counts as seen free by a view only if it lies this much nearer than every
# surrounding pixel's measured range (the ranges' noise, 2 mm std, stays below it)
FREE_TOLERANCE = 0.01


def seen_free(views: Sequence[View], x: Float[np.ndarray, "m 3"]) -> np.ndarray:
    """Which points ``x`` [m] some view saw free space at: projected into its image, nearer by
    :data:`FREE_TOLERANCE` than the ranges of all four pixels around the projection (at a depth
    edge the nearer surface's pixel keeps a point occupied, so free space is never claimed
    between two rays that disagree)."""
    free = np.zeros(len(x), dtype=bool)
    for v in views:
        h, w = v.depth.shape
        local = (x - v.pos) @ v.axes  # (m, 3): right, down, forward
        z = local[:, 2]
        ahead = z > 1e-6
        zs = np.where(ahead, z, 1.0)
        col = (local[:, 0] / zs / v.tan_half[0] + 1) / 2 * w - 0.5
        row = (local[:, 1] / zs / v.tan_half[1] + 1) / 2 * h - 0.5
        c0, r0 = np.floor(col).astype(np.int64), np.floor(row).astype(np.int64)
        inside = ahead & (c0 >= 0) & (c0 + 1 < w) & (r0 >= 0) & (r0 + 1 < h)
        c0, r0 = np.where(inside, c0, 0), np.where(inside, r0, 0)
        near = np.minimum(
            np.minimum(v.depth[r0, c0], v.depth[r0, c0 + 1]),
            np.minimum(v.depth[r0 + 1, c0], v.depth[r0 + 1, c0 + 1]),
        )
        free |= inside & (np.linalg.norm(x - v.pos, axis=1) < near - FREE_TOLERANCE)
    return free


def _inside(x: np.ndarray, o: np.ndarray, cell: float, dims) -> tuple[np.ndarray, np.ndarray]:
    """Which points ``x`` lie in the grid, and the flat indices of their cells."""
    idx = np.floor((x - o) / cell).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.asarray(dims)), axis=1)
    return inside, np.ravel_multi_index(tuple(idx[inside].T), dims)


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


def _mover(pts: np.ndarray, behind: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, float]:
    """A moving cluster's body: centre [m], half sides [m] and radius [m] (the module
    docstring's smaller of the sphere and the box; ``behind``: its shadow samples, None for
    spheres only)."""
    centre = _centre(pts)
    radius = float(np.linalg.norm(pts - centre, axis=1).max())
    if behind is None:
        return centre, np.zeros(3), radius
    inside = behind[np.linalg.norm(behind - centre, axis=1) <= radius]
    both = np.concatenate([pts, inside])
    lo, hi = both.min(axis=0), both.max(axis=0)
    if np.prod(hi - lo) < 4 / 3 * math.pi * radius**3:
        return (lo + hi) / 2, (hi - lo) / 2, 0.0
    return centre, np.zeros(3), radius


def _shadow_samples(
    views: Sequence[View], seen_by: np.ndarray, p: np.ndarray, cell: float, shadow: float
) -> np.ndarray:
    """Samples every half cell up to ``shadow`` [m] behind the points ``p``, along the ray from
    the camera that saw each (``seen_by``: view indices), that no view saw free
    (:func:`seen_free`): (k, 3) [m]."""
    if not len(p):
        return np.zeros((0, 3))
    cams = np.stack([v.pos for v in views])
    d = p - cams[seen_by]
    d /= np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    step = cell / 2
    k = max(1, math.ceil(shadow / step))
    behind = (p[:, None] + (step * np.arange(1, k + 1))[None, :, None] * d[:, None]).reshape(-1, 3)
    return behind[~seen_free(views, behind)]


def _nearest_points(
    pts: np.ndarray, o: np.ndarray, cell: float, dims, extra: np.ndarray | None = None
) -> np.ndarray:
    """(nx, ny, nz, 3): for each cell, a point of ``pts`` and the shadow samples ``extra``
    nearest to its centre — exactly (a k-d tree) for the cells within :data:`EXACT_BAND` of
    them, beyond that the mean point of the nearest occupied cell (SciPy's exact EDT finds
    it)."""
    inside, flat = _inside(pts, o, cell, dims)
    both, both_flat = pts[inside], flat
    if extra is not None and len(extra):
        e_in, e_flat = _inside(extra, o, cell, dims)
        both, both_flat = np.concatenate([both, extra[e_in]]), np.concatenate([flat, e_flat])
    centres = [o[a] + (np.arange(dims[a]) + 0.5) * cell for a in range(3)]
    grid = np.stack(np.meshgrid(*centres, indexing="ij"), axis=-1).reshape(-1, 3)
    if not len(both):  # nothing seen: a point far beyond the grid's corner
        return np.broadcast_to(o + 10 * cell * np.asarray(dims), (*dims, 3)).copy()
    # an occupied cell's mean point: of its hits, or of its shadow samples where it has no hit
    # (samples behind a hit would pull the mean off the surface)
    hit = np.bincount(flat, minlength=math.prod(dims)) > 0
    keep = hit[both_flat] == (np.arange(len(both)) < len(flat))
    count = np.bincount(both_flat[keep], minlength=len(hit)).astype(np.float64)
    rep = np.stack([np.bincount(both_flat[keep], both[keep, a], minlength=len(hit)).astype(float)
                    for a in range(3)], -1)  # fmt: skip
    occupied = count > 0
    rep[occupied] /= count[occupied, None]
    free = ~occupied.reshape(dims)
    nearest = ndimage.distance_transform_edt(free, return_distances=False, return_indices=True)
    near = rep[np.ravel_multi_index(tuple(nearest), dims).reshape(-1)]
    band = np.linalg.norm(grid - near, axis=1) < EXACT_BAND
    _, idx = cKDTree(both).query(grid[band], workers=-1)
    near[band] = both[idx]
    return near.reshape(*dims, 3)


def map_distance(
    dm: DistanceMap, x: Float[Array, "m 3"], t: Float[Array, ""] | None = None
) -> Float[Array, " m"]:
    """Distance [m] of points ``x`` [m] to the map at time ``t`` [s] (default: the frame's): the
    estimate of the 8 cells around each query (:func:`~icf_jax.world.map_lookup.block_estimate`;
    the cells clamped to the grid's border), or a mover's distance, whichever is nearer."""
    near = dm.near
    i0 = corner_cells(near.shape, dm.origin, dm.cell, x, jnp)
    i = i0[:, None, :] + jnp.asarray(CORNERS, jnp.int32)[None]  # (m, 8, 3)
    p = near[i[..., 0], i[..., 1], i[..., 2]]
    centres = jnp.asarray(dm.origin, x.dtype) + (i + 0.5) * dm.cell
    grid = block_estimate(centres, p, x, dm.cell, jnp)
    if dm.mover_radius.shape[0] == 0:
        return grid
    dt = jnp.zeros((), x.dtype) if t is None else t - dm.t0
    centres = dm.mover_pos + dt * dm.mover_vel
    return jnp.minimum(grid, mover_distance(x, centres, dm.mover_half, dm.mover_radius, jnp))
