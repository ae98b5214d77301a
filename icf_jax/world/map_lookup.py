"""How a query reads a distance map's cells, in NumPy or JAX alike (``xp``), importing no JAX:
the global planner's worker (:mod:`icf_jax.global_planning.validity`) and the agents
(:func:`icf_jax.world.distance_map.map_distance`) share it."""

from __future__ import annotations

import numpy as np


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


def cell_estimate(c, p, x, cell: float, xp):
    """One cell's estimate of the distance [m] at ``x`` (m, 3), given the cell's centre ``c`` and
    the map's point ``p`` nearest to it (both (m, 3)): the height of ``x`` over the plane through
    ``p`` normal to ``p -> c``. Exact where the points form a plane; never above the distance to
    ``p`` (so never more optimistic than the points themselves); below the truth near a convex
    edge. Where ``x`` lies behind that plane (a cell on the other side of a thin surface) or the
    cell sits on a point (``|c - p|`` under a quarter cell: no direction), the distance to ``p``:
    never negative."""
    v, d = c - p, x - p
    r = _sqrt(xp, _dot(xp, v, v))
    along = _dot(xp, d, v) / xp.maximum(r, 1e-12)
    return xp.where((r > cell / 4) & (along >= 0), along, _sqrt(xp, _dot(xp, d, d)))


def corner_cells(shape, origin, cell: float, x, xp):
    """Lower corner indices (m, 3) of the 8 cells whose centres surround each query ``x`` (m, 3)
    [m] (clamped into a grid of ``shape`` cells from ``origin``, side ``cell``)."""
    n = xp.asarray(shape[:3])
    u = (x - xp.asarray(origin, dtype=x.dtype)) / cell - 0.5
    return xp.clip(xp.floor(u), 0, n - 2).astype(xp.int32)
