"""`PointCloud`: what the planner sees of the obstacles — points with outward normals.

A cloud has a fixed capacity (padding has ``valid = False``), so scenes of different sizes and
moving obstacles never change shapes. Two sources:

- **Primitives** (:func:`cloud_template` + :func:`cloud_at`): the surface of every obstacle is
  sampled at a chosen spacing with analytic normals, *all faces* (not only those visible from a
  sensor: the circular-field force keeps only points whose surface faces the control point,
  n . d < 0, which is the visibility test per control point). Obstacles translate but do not
  rotate, so the template stores each point as its offset from its obstacle's position in the
  world frame (the orientation folded in once) and ``cloud_at`` only adds the obstacles'
  positions at time t; each point gets its obstacle's velocity. Obstacle ids are the obstacles'
  indices (segmentation is exact). Each obstacle's points fill whole blocks of slots
  (the last one padded with invalid slots), so a block is one obstacle moving with one velocity:
  the forces then sum the points per block and apply the relative velocity and the field vector
  once per block (``fields.circular``, the rigid path).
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
    forces factor the same way. ``block`` (static) promises that the slots come in blocks of
    that many consecutive points of one obstacle with one velocity (a posed
    :class:`CloudTemplate`; 1: no such structure): the forces then factor per block.
    """

    points: Float[Array, "n 3"]
    normals: Float[Array, "n 3"]
    velocities: Float[Array, "n 3"]
    obstacle_id: Int[Array, " n"]
    valid: Bool[Array, " n"]
    still: bool = static(default=False)
    block: int = static(default=1)
    # a posed template (:func:`cloud_at`) also keeps its two parts, points = block_offset + its
    # block's block_origin: the template's offsets are the same for every agent, so the GPU
    # pair kernel (``fields.pair_kernel``) reads them instead of a posed cloud per agent
    block_offset: Float[Array, "n 3"] | None = None
    block_origin: Float[Array, "blocks 3"] | None = None

    @property
    def capacity(self) -> int:
        return int(self.points.shape[0])


# Slots per block of a template (one obstacle per block), by platform. Larger blocks make the
# per-block sums of the rigid force path cheaper and waste more padding slots (up to a block
# less one per obstacle). Measured (docs/benchmarks.md, "Rigid clouds"), 1,000 moving points:
# on 2 CPU cores, 64 agents, 16 / 32 / 64 gave 65.6k / 85.3k / 84.5k agent-steps/s in one
# process (2026-12-24, thirteenth session; within the spread when first measured, 38-39k, on
# the code of then); on an H100 4.3 / 6.6 / 8.0 / 9.2e6 agent-steps/s for 16 / 32 / 64 / 128
# (4,096 agents): XLA's GPU reduction over a row of 16 is slow. GPUs now sum the blocks in one
# kernel (``fields.pair_kernel``), fastest with 64 (H200: 1.51 / 1.76 / 1.66e7 for 32 / 64 /
# 128). On CPU 32 wastes half the padding of 64 at the same speed.
BLOCK = 32
GPU_BLOCK = 64


COMPONENTS = ("points", "normals", "velocities")  # a cloud's (..., 3) fields


def as_rows(cloud: PointCloud) -> tuple[Float[Array, "rows ..."], PointCloud]:
    """The cloud's points, normals and velocities as one array of component rows (9, ...), and
    the rest of the cloud (those three fields None); :func:`from_rows` inverts it.

    A layout for the force loops: XLA fuses a transpose of (n, 3) arrays into its consumer, so a
    loop over the points gathers every component with shuffles; from rows it reads them
    contiguously (the transposes of :func:`from_rows` cancel against the loop's). Materialised
    once (the controller keeps a new cloud this way; the agents' rollouts behind an
    optimisation barrier), it made the public command at 1,000 points 15 % and 64 agents on a
    fixed cloud 26-35 % faster on 2 CPU cores (docs/benchmarks.md)."""
    rows = jnp.concatenate([jnp.moveaxis(getattr(cloud, f), -1, 0) for f in COMPONENTS])
    return rows, cloud.replace(points=None, normals=None, velocities=None)


def from_rows(rows: Float[Array, "rows ..."], rest: PointCloud) -> PointCloud:
    """The cloud that :func:`as_rows` split."""
    parts = {f: jnp.moveaxis(rows[3 * i : 3 * i + 3], 0, -1) for i, f in enumerate(COMPONENTS)}
    return rest.replace(**parts)


def default_block() -> int:
    """The block size for templates made on this process's default JAX backend."""
    return BLOCK if jax.default_backend() == "cpu" else GPU_BLOCK


def cloud_capacity(slots: int, block: int = 1) -> int:
    """The capacity for a template of ``slots`` slots in blocks of ``block``: the next of 64,
    96, 128, 192, 256, 384, ... (powers of two and 1.5 times them) that is a multiple of the
    block: few distinct shapes across scenes (each one a compilation), at most a third of the
    slots padding (every slot costs the agents' force loop the same, valid or not)."""
    size = 64
    while size < slots or size % block:
        size = size * 3 // 2 if size & (size - 1) == 0 else size * 4 // 3
    return size


class CloudTemplate(PyTree):
    """Surface samples of primitives, to be posed by :func:`cloud_at`: each point's offset from
    its obstacle's position and its outward normal, both in the world frame [m]; every obstacle
    fills whole blocks of ``block`` slots (module docstring; 1, the default for a template made
    by hand: any order)."""

    local_points: Float[Array, "n 3"]
    local_normals: Float[Array, "n 3"]
    obstacle_id: Int[Array, " n"]
    valid: Bool[Array, " n"]
    block: int = static(default=1)


def sample_surface(ob: Obstacle, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the surface of ``ob`` (its own frame) about ``spacing`` apart, and normals (the
    shape's sampler, ``shapes.SHAPES``)."""
    if not (math.isfinite(spacing) and spacing > 0):
        raise ObstacleError(f"sampling spacing {spacing} must be a positive length [m]")
    return SHAPES[ob.shape].sample(np.asarray(ob.size, dtype=np.float64), spacing)


def cloud_template(
    obstacles: Sequence[Obstacle],
    spacing: float,
    capacity: int | None = None,
    dtype: jnp.dtype | type = jnp.float32,
    block: int | None = None,
) -> CloudTemplate:
    """Sample all obstacles into a template of ``capacity`` slots (error if they don't fit;
    None: :func:`cloud_capacity` of the slots needed); each obstacle takes its points rounded up
    to whole blocks of ``block`` slots, by default :func:`default_block`."""
    samples = [sample_surface(ob, spacing) for ob in obstacles]
    return pack_template(
        [p @ ob.rot.T for ob, (p, _) in zip(obstacles, samples, strict=True)],
        [n @ ob.rot.T for ob, (_, n) in zip(obstacles, samples, strict=True)],
        capacity,
        dtype,
        [ob.name or f"#{i}" for i, ob in enumerate(obstacles)],
        block,
    )


def pack_template(
    offsets: Sequence[np.ndarray],
    normals: Sequence[np.ndarray],
    capacity: int | None = None,
    dtype: jnp.dtype | type = jnp.float32,
    names: Sequence[str] | None = None,
    block: int | None = None,
) -> CloudTemplate:
    """A template from each obstacle's points: world-frame offsets from its position and unit
    normals, (m_i, 3) arrays per obstacle (obstacle i is row i of the scene's ObstacleSet), in
    blocks of ``block`` slots (default :func:`default_block`) and ``capacity`` slots (default
    :func:`cloud_capacity` of those needed)."""
    size = default_block() if block is None else int(block)
    if size < 1:
        raise ObstacleError(f"block size {block} must be a positive number of slots")
    blocks = [-(-len(p) // size) for p in offsets]
    total = size * sum(blocks)
    if capacity is None:
        capacity = cloud_capacity(total, size)
    if total > capacity or capacity % size:
        names = names or [f"#{i}" for i in range(len(offsets))]
        counts = {name: len(p) for name, p in zip(names, offsets, strict=True)}
        raise ObstacleError(
            f"sampling gives {sum(counts.values())} points {counts} in {total} slots (blocks of "
            f"{size} per obstacle), more than the cloud capacity {capacity}; raise the capacity "
            f"(a multiple of {size}) or the spacing"
            if total > capacity
            else f"cloud capacity {capacity} must be a multiple of the block size {size}"
        )
    pts = np.zeros((capacity, 3))
    nrm = np.zeros((capacity, 3))
    nrm[:, 2] = 1.0
    ids = np.zeros(capacity, dtype=np.int32)
    valid = np.zeros(capacity, dtype=bool)
    start = 0
    for i, (p, n, b) in enumerate(zip(offsets, normals, blocks, strict=True)):
        m = len(p)
        pts[start : start + m] = p
        nrm[start : start + m] = n
        valid[start : start + m] = True
        ids[start : start + size * b] = i
        start += size * b
    return CloudTemplate(
        local_points=jnp.asarray(pts, dtype=dtype),
        local_normals=jnp.asarray(nrm, dtype=dtype),
        obstacle_id=jnp.asarray(ids),
        valid=jnp.asarray(valid),
        block=size,
    )


def cloud_at(template: CloudTemplate, obs: ObstacleSet, t: Float[ArrayLike, ""]) -> PointCloud:
    """The cloud with every obstacle at its position at time ``t`` [s] (jittable; shapes fixed).

    Positions and velocities are looked up once per block and broadcast over its slots: the
    posed points are a broadcast add that XLA fuses into the force loop, with no per-point
    gather (measured in docs/benchmarks.md, "Rigid clouds")."""
    positions, velocities = obstacle_states(obs, t)
    m = template.block
    nb = template.local_points.shape[0] // m
    block_id = template.obstacle_id[::m]

    def per_slot(a: Array) -> Array:  # (nb, ...) -> (n, ...): each block's value on its slots
        return jnp.broadcast_to(a[:, None], (nb, m, *a.shape[1:])).reshape(nb * m, *a.shape[1:])

    offsets = template.local_points.reshape(nb, m, 3)
    origins = positions[block_id]
    return PointCloud(
        points=(origins[:, None, :] + offsets).reshape(nb * m, 3),
        normals=template.local_normals,
        velocities=per_slot(velocities[block_id]),
        obstacle_id=template.obstacle_id,
        valid=template.valid & per_slot(obs.valid[block_id]),
        block=m,
        block_offset=template.local_points if m > 1 else None,
        block_origin=origins if m > 1 else None,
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


def padded(cloud: PointCloud, capacity: int) -> PointCloud:
    """``cloud`` with masked-out points (far away, like :func:`empty_cloud`'s) appended up to
    ``capacity`` slots; the same forces. Only for clouds without block structure (block 1)."""
    extra = capacity - cloud.capacity
    if extra < 0 or cloud.block != 1:
        raise ValueError(
            f"padded: a cloud of {cloud.capacity} slots (block {cloud.block}) cannot be padded "
            f"to {capacity}; expected capacity >= its slots and block 1"
        )
    fill = empty_cloud(extra, dtype=cloud.points.dtype)
    return cloud.replace(
        **{
            name: jnp.concatenate([getattr(cloud, name), getattr(fill, name)])
            for name in (*COMPONENTS, "obstacle_id", "valid")
        }
    )


def _check_points(points: ArrayLike) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ObstacleError(f"points must have shape (n, 3), got {pts.shape}")
    bad = ~np.all(np.isfinite(pts), axis=1)
    if bad.any():
        raise ObstacleError(f"points contain NaN/inf at rows {np.flatnonzero(bad)[:10].tolist()}")
    return pts
