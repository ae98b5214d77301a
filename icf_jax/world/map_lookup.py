"""How a query reads a distance map's cells, in NumPy or JAX alike (``xp``), importing no JAX:
the global planner's worker (:mod:`icf_jax.global_planning.validity`) and the agents
(:func:`icf_jax.world.distance_map.map_distance`) share it."""

from __future__ import annotations

import numpy as np

from .shapes import SHAPES


def _dot(xp, a, b):
    """Row-wise dot products over the last axis (NumPy's einsum avoids the product's temporary:
    the planner's validity check is a few small arrays, per-call overhead its cost)."""
    if xp is np:
        return np.einsum("...i,...i->...", a, b)
    return xp.sum(a * b, axis=-1)


def _sqrt(xp, q):
    """sqrt(q) for q >= 0, with a finite gradient at 0 (JAX); plain in NumPy."""
    if xp is np:
        return np.sqrt(q)
    return xp.where(q > 0, xp.sqrt(xp.where(q > 0, q, 1.0)), 0.0)


# offsets of the 8 cells around a query from its lower corner cell
CORNERS = np.array([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)])


def block_estimate(c, p, x, cell: float, xp):
    """The map's distance estimate [m] at ``x`` (m, 3) from the 8 cells around it: their
    centres ``c`` and the map's points ``p`` nearest to them (both (m, 8, 3)).

    Each cell gives a tangent plane: through ``p`` normal to ``p -> c`` (the distance field's
    gradient at ``c``), exact for a plane. Where the surface is convex (a box's edge: its cells'
    planes tilt apart) every tangent plane lies below the distance field, so the highest plane
    is the best of these lower bounds; where two pieces of surface face each other (a concave
    corner, two objects) the nearer piece decides. So the cells are grouped: two cells belong
    together when neither one's point lies in front of the other's plane (a 3 mm tolerance for
    the points' noise made the map of static2's dense cloud 5 mm optimistic, measured); each
    cell's estimate is the highest plane of its group, the query's the lowest estimate over the
    cells, never above the distance to the nearest of the 8 points and never negative (behind
    every plane of a group, as inside a body: 0, contact). (The lowest plane over all cells, the
    first version, was 2.4 cm below the truth beside a box's edge, measured in dynamic2.) A cell
    sitting on its point (``|c - p|`` under a quarter cell: no direction) gives the distance to
    its point."""
    n, height, point, aimed = tangent_planes(c, p, x, cell, xp)
    return grouped_estimate(p, n, height, point, aimed, xp)


def tangent_planes(c, p, x, cell: float, xp):
    """The 8 cells' planes at ``x`` (:func:`block_estimate`'s arguments): their normals (m, 8,
    3), the heights of ``x`` over them (m, 8; -inf for a cell sitting on its point), the
    distances from ``x`` to the points (m, 8) and which cells have a direction (m, 8)."""
    v, d = c - p, x[..., None, :] - p
    r = _sqrt(xp, _dot(xp, v, v))
    aimed = r > cell / 4
    n = v / xp.maximum(r, 1e-12)[..., None]
    height = xp.where(aimed, _dot(xp, d, n), -xp.inf)
    return n, height, _sqrt(xp, _dot(xp, d, d)), aimed


def estimate_bounds(height, point, aimed, xp):
    """Bounds (m,) on :func:`block_estimate` from :func:`tangent_planes` alone (no grouping):
    the lowest plane (each cell's group holds at least its own plane) and the nearest point."""
    cap = xp.min(point, axis=-1)
    low = xp.maximum(xp.min(xp.where(aimed, height, point), axis=-1), 0.0)
    return xp.minimum(low, cap), cap


def grouped_estimate(p, n, height, point, aimed, xp):
    """:func:`block_estimate` from the cells' points and :func:`tangent_planes`."""
    # gap[i, j]: how far cell j's point lies in front of cell i's plane
    gap = xp.matmul(n, xp.swapaxes(p, -1, -2)) - _dot(xp, n, p)[..., None]
    # (1 um: two cells often share their point, whose gap is then rounding; float32 rounds n . p
    # to ~1e-7 m near the robot, more for the far points of empty cells: each cell is in its own
    # group regardless)
    together = xp.maximum(gap, xp.swapaxes(gap, -1, -2)) <= 1e-6
    together = (together | xp.eye(8, dtype=bool)) & aimed[..., None, :]
    best = xp.max(xp.where(together, height[..., None, :], -xp.inf), axis=-1)
    best = xp.where(aimed, best, point)
    return xp.minimum(xp.maximum(xp.min(best, axis=-1), 0.0), xp.min(point, axis=-1))


def mover_distance(x, centre, half, radius, xp):
    """Distance [m] of queries ``x`` (m, 3) to the nearest mover (m,): each a rounded box,
    ``radius`` about the axis-aligned box of half sides ``half`` about ``centre`` ((k, 3),
    (k, 3), (k,); a sphere has ``half`` 0, a box ``radius`` 0, padding radius -inf). The box's
    distance is the obstacle table's (:data:`~icf_jax.world.shapes.SHAPES`)."""
    box = SHAPES["box"].distance(xp, x[:, None, :] - centre[None], half[None])
    return xp.min(box - radius[None], axis=1)


def corner_cells(shape, origin, cell: float, x, xp):
    """Lower corner indices (m, 3) of the 8 cells whose centres surround each query ``x`` (m, 3)
    [m] (clamped into a grid of ``shape`` cells from ``origin``, side ``cell``)."""
    n = xp.asarray(shape[:3])
    u = (x - xp.asarray(origin, dtype=x.dtype)) / cell - 0.5
    return xp.clip(xp.floor(u), 0, n - 2).astype(xp.int32)
