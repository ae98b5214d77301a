"""Voxel-grid downsampling of a point cloud that keeps normals, velocities and obstacle ids.

Points are grouped by (voxel, obstacle id, normal class), the normal class being the signed axis
closest to the normal (six cones): one point per group, at the group's mean position, with the
group's mean normal (renormalised; the normals of one class lie within 90 degrees of one axis, so
their mean never cancels) and mean velocity. Keying by obstacle and normal class keeps the two
faces of a board thinner than a voxel apart, and points of different obstacles unmixed — so the
segmentation, and the facing test n . d < 0 of the circular fields, survive the downsampling.

Host-side NumPy: run it when a cloud arrives (once for a static scene, once per sensor frame).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..robot.model import RobotModel
from .cloud import PointCloud
from .obstacles import ObstacleError


def default_voxel(model: RobotModel) -> float:
    """The default voxel size [m]: the median radius of the robot's collision spheres (2.8 cm
    for the Panda), so a gap left between two kept points is narrower than a typical sphere."""
    return float(np.median(np.asarray(model.sphere_radius, dtype=np.float64)))


def voxel_downsample(cloud: PointCloud, voxel: float, capacity: int | None = None) -> PointCloud:
    """One point per (voxel of side ``voxel`` [m], obstacle, normal class) of ``cloud``'s valid
    points, in a cloud of ``capacity`` slots (``cloud``'s capacity unless given; an error if the
    downsampled points do not fit)."""
    if not (math.isfinite(voxel) and voxel > 0):
        raise ObstacleError(f"voxel size {voxel} must be a positive length [m]")
    valid = np.asarray(cloud.valid, dtype=bool)
    pts = np.asarray(cloud.points, dtype=np.float64)[valid]
    nrm = np.asarray(cloud.normals, dtype=np.float64)[valid]
    vel = np.asarray(cloud.velocities, dtype=np.float64)[valid]
    ids = np.asarray(cloud.obstacle_id, dtype=np.int64)[valid]
    capacity = cloud.capacity if capacity is None else int(capacity)
    dtype = cloud.points.dtype
    if len(pts) == 0:
        return _padded(
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            ids,
            capacity,
            dtype,
            cloud.still,
        )
    cell = np.floor((pts - pts.min(axis=0)) / voxel).astype(np.int64)
    axis = np.argmax(np.abs(nrm), axis=1)
    sign = np.take_along_axis(nrm, axis[:, None], axis=1)[:, 0] > 0
    normal_class = 2 * axis + sign
    dims = cell.max(axis=0) + 1
    key = ((cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]) * 6 + normal_class
    key = key * (int(ids.max()) + 1) + ids
    _, first, group = np.unique(key, return_index=True, return_inverse=True)
    num = len(first)
    if num > capacity:
        raise ObstacleError(
            f"voxel size {voxel} m leaves {num} points, more than the capacity {capacity}; raise "
            "the capacity or the voxel size"
        )
    size = np.bincount(group, minlength=num).astype(np.float64)[:, None]

    def mean(a: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(group, a[:, i], minlength=num) for i in range(3)], 1) / size

    n = mean(nrm)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return _padded(mean(pts), n, mean(vel), ids[first], capacity, dtype, cloud.still)


def _padded(pts, nrm, vel, ids, capacity: int, dtype, still: bool) -> PointCloud:
    pad = capacity - len(pts)
    far = np.full((pad, 3), 1e3)
    up = np.tile([0.0, 0.0, 1.0], (pad, 1))
    return PointCloud(
        points=jnp.asarray(np.concatenate([pts, far]), dtype),
        normals=jnp.asarray(np.concatenate([nrm, up]), dtype),
        velocities=jnp.asarray(np.concatenate([vel, np.zeros((pad, 3))]), dtype),
        obstacle_id=jnp.asarray(np.concatenate([ids[: len(pts)], np.zeros(pad, int)]), jnp.int32),
        valid=jnp.arange(capacity) < len(pts),
        still=still,
    )
