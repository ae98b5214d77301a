"""`PointCloud`: what the planner sees of the obstacles — points with outward normals.

A cloud has a fixed capacity (padding has ``valid = False``), so scenes of different sizes and
moving obstacles never change shapes. Two sources:

- **Primitives** (:func:`cloud_template` + :func:`cloud_at`): the surface of every obstacle is
  sampled at a chosen spacing with analytic normals, *all faces* (not only those visible from a
  sensor: the circular-field force keeps only points whose surface faces the control point,
  n . d < 0, which is the visibility test per control point). Points are stored in the obstacle
  frames; ``cloud_at`` moves them to the obstacles' poses at time t and gives each point its
  obstacle's velocity. Obstacle ids are the obstacles' indices (segmentation is exact).
- **Raw points** (:func:`cloud_from_points`): Euclidean clustering segments the points into
  obstacles, and normals are estimated from the k nearest neighbours (PCA), oriented toward a
  sensor position if given, else away from their cluster's centroid (right for convex clusters).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._pytree import PyTree, static
from .obstacles import Obstacle, ObstacleError
from .primitives import ObstacleSet, obstacle_states
from .shapes import SHAPES


class PointCloud(PyTree):
    """Obstacle points in the world frame (m), outward unit normals, velocities (m/s).

    ``still`` (static) promises that every velocity is zero (a static scene, a sensor cloud
    without velocities): the relative velocity is then one vector per control point, and the
    forces factor the same way.
    """

    points: Float[Array, "n 3"]
    normals: Float[Array, "n 3"]
    velocities: Float[Array, "n 3"]
    obstacle_id: Int[Array, " n"]
    valid: Bool[Array, " n"]
    still: bool = static(default=False)

    @property
    def capacity(self) -> int:
        return int(self.points.shape[0])


class CloudTemplate(PyTree):
    """Surface samples of primitives in their own frames, to be posed by :func:`cloud_at`."""

    local_points: Float[Array, "n 3"]
    local_normals: Float[Array, "n 3"]
    obstacle_id: Int[Array, " n"]
    valid: Bool[Array, " n"]


def sample_surface(ob: Obstacle, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the surface of ``ob`` (its own frame) about ``spacing`` apart, and normals (the
    shape's sampler, ``shapes.SHAPES``)."""
    if not (math.isfinite(spacing) and spacing > 0):
        raise ObstacleError(f"sampling spacing {spacing} must be a positive length [m]")
    return SHAPES[ob.shape].sample(np.asarray(ob.size, dtype=np.float64), spacing)


def cloud_template(
    obstacles: Sequence[Obstacle],
    spacing: float,
    capacity: int,
    dtype: jnp.dtype | type = jnp.float32,
) -> CloudTemplate:
    """Sample all obstacles into a template of ``capacity`` points (error if they don't fit)."""
    samples = [sample_surface(ob, spacing) for ob in obstacles]
    total = sum(len(p) for p, _ in samples)
    if total > capacity:
        counts = {
            ob.name or f"#{i}": len(p)
            for i, (ob, (p, _)) in enumerate(zip(obstacles, samples, strict=True))
        }
        raise ObstacleError(
            f"sampling at spacing {spacing} m gives {total} points {counts}, more than the cloud "
            f"capacity {capacity}; raise the capacity or the spacing"
        )
    pts = np.zeros((capacity, 3))
    nrm = np.zeros((capacity, 3))
    nrm[:, 2] = 1.0
    ids = np.zeros(capacity, dtype=np.int32)
    start = 0
    for i, (p, n) in enumerate(samples):
        pts[start : start + len(p)] = p
        nrm[start : start + len(p)] = n
        ids[start : start + len(p)] = i
        start += len(p)
    return CloudTemplate(
        local_points=jnp.asarray(pts, dtype=dtype),
        local_normals=jnp.asarray(nrm, dtype=dtype),
        obstacle_id=jnp.asarray(ids),
        valid=jnp.arange(capacity) < total,
    )


def cloud_at(template: CloudTemplate, obs: ObstacleSet, t: Float[ArrayLike, ""]) -> PointCloud:
    """The cloud with every obstacle at its pose at time ``t`` [s] (jittable; shapes fixed)."""
    positions, velocities = obstacle_states(obs, t)
    rot = obs.rot[template.obstacle_id]
    points = positions[template.obstacle_id] + jnp.einsum(
        "nij,nj->ni", rot, template.local_points, precision=jax.lax.Precision.HIGHEST
    )
    normals = jnp.einsum(
        "nij,nj->ni", rot, template.local_normals, precision=jax.lax.Precision.HIGHEST
    )
    return PointCloud(
        points=points,
        normals=normals,
        velocities=velocities[template.obstacle_id],
        obstacle_id=template.obstacle_id,
        valid=template.valid & obs.valid[template.obstacle_id],
    )


def estimate_normals(
    points: Float[ArrayLike, "n 3"], k: int = 8, sensor: Float[ArrayLike, " 3"] | None = None
) -> np.ndarray:
    """Unit normals from the k nearest neighbours (smallest principal axis).

    Oriented toward ``sensor`` if given (one position, or one per point: several cameras),
    else away from the centroid of ``points`` (use it per segmented obstacle; correct for convex
    obstacles).
    """
    from scipy.spatial import cKDTree

    pts = _check_points(points)
    k = min(k, len(pts))
    if k < 3:
        raise ObstacleError(f"normal estimation needs at least 3 points, got {len(pts)}")
    _, idx = cKDTree(pts).query(pts, k=k)
    nb = pts[idx] - pts[idx].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    normals = vecs[:, :, 0]
    ref = pts - pts.mean(axis=0) if sensor is None else np.asarray(sensor, float) - pts
    return normals * np.where(np.sum(normals * ref, axis=1) < 0, -1.0, 1.0)[:, None]


def cluster_points(points: Float[ArrayLike, "n 3"], radius: float) -> np.ndarray:
    """Euclidean clustering: labels 0..k-1, points closer than ``radius`` share a label.

    Labels are ordered by each cluster's first point.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pts = _check_points(points)
    pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
    n = len(pts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(np.argsort(first))  # relabel by first appearance
    return order[labels]


def cloud_from_points(
    points: Float[ArrayLike, "n 3"],
    capacity: int,
    *,
    cluster_radius: float,
    k: int = 8,
    sensor: Float[ArrayLike, "... 3"] | None = None,
    velocities: Float[ArrayLike, "n 3"] | None = None,
    dtype: jnp.dtype | type = jnp.float32,
) -> PointCloud:
    """A segmented cloud with estimated normals from raw points (e.g. a depth camera)."""
    pts = _check_points(points)
    if len(pts) > capacity:
        raise ObstacleError(f"{len(pts)} points do not fit the cloud capacity {capacity}")
    labels = cluster_points(pts, cluster_radius)
    normals = np.zeros_like(pts)
    for c in range(labels.max() + 1):
        members = labels == c
        if members.sum() >= 3:
            at = sensor if sensor is None or np.ndim(sensor) == 1 else np.asarray(sensor)[members]
            normals[members] = estimate_normals(pts[members], k, at)
        elif sensor is not None:  # too few points for a plane: facing the sensor that saw it
            to = np.broadcast_to(np.asarray(sensor, float), pts.shape)[members] - pts[members]
            normals[members] = to / np.maximum(np.linalg.norm(to, axis=1, keepdims=True), 1e-9)
        else:  # too few points for a plane and no sensor: an arbitrary (up) normal
            normals[members] = [0.0, 0.0, 1.0]
    vel = np.zeros_like(pts) if velocities is None else np.asarray(velocities, dtype=np.float64)
    if vel.shape != pts.shape or not np.all(np.isfinite(vel)):
        raise ObstacleError(f"velocities must be finite with shape {pts.shape}, got {vel.shape}")
    pad = capacity - len(pts)

    def padded(x: np.ndarray, fill: float = 0.0) -> Array:
        return jnp.asarray(np.concatenate([x, np.full((pad, 3), fill)]), dtype=dtype)

    return PointCloud(
        points=padded(pts, 1e3),
        normals=padded(normals),
        velocities=padded(vel),
        obstacle_id=jnp.asarray(np.concatenate([labels, np.zeros(pad, dtype=int)]), jnp.int32),
        valid=jnp.arange(capacity) < len(pts),
        still=velocities is None,
    )


def empty_cloud(capacity: int, *, moving: bool = False, dtype=jnp.float32) -> PointCloud:
    """A cloud of ``capacity`` masked-out points (nothing sensed), far from everything."""
    z = jnp.zeros((capacity, 3), dtype)
    return PointCloud(
        points=z + 1e3,
        normals=z,
        velocities=z,
        obstacle_id=jnp.zeros(capacity, jnp.int32),
        valid=jnp.zeros(capacity, bool),
        still=not moving,
    )


def _check_points(points: ArrayLike) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ObstacleError(f"points must have shape (n, 3), got {pts.shape}")
    bad = ~np.all(np.isfinite(pts), axis=1)
    if bad.any():
        raise ObstacleError(f"points contain NaN/inf at rows {np.flatnonzero(bad)[:10].tolist()}")
    return pts
