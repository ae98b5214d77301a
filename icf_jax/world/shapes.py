"""Obstacle shapes: one table entry per primitive (``SHAPES``), JAX-free.

Each :class:`Shape` holds everything the library does with that primitive: how many size values
it takes, its exact signed distance (one function for NumPy and JAX: it takes the array module),
its surface sampling with outward normals, its bounding radius, its MuJoCo geom type and how the
viewer draws it (a viser scene method and its arguments). The JAX distance
(``primitives.signed_distance``), the planner's NumPy distance (``validity.primitive_distance``),
the cloud sampler, the judge's MuJoCo model and the viewer all dispatch through this table.

Adding a primitive is one entry here: size convention, ``distance(xp, local, size)`` on points
in the obstacle's frame (``local`` (..., 3), ``size`` (..., 3) zero-padded, broadcastable),
``sample(size, spacing)`` -> (points, normals) in its frame, ``bounding_radius(size)``,
``half_extent(size)`` (the half sizes of its bounding box in its frame), the
``mujoco.mjtGeom`` member name with MuJoCo's size convention, ``draw`` (the viser method
and its keyword arguments from the size) and ``c_distance`` (the distance in C, for the
pre-planner's compiled checker). An unknown shape name is refused by ``Obstacle``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np


def _length(xp, *c):
    """|(c_0, c_1, ...)| of components, with a gradient that is finite (zero) at 0. Written
    component by component (no reduction over a 3-long axis): under JAX such short reductions
    and the primitive's frame change as a matrix product become small kernels of their own
    instead of fusing with the rest (measured 16 -> 5 us per agent state for the 59 spheres'
    distances, kinematics included, docs/benchmarks.md)."""
    sq = c[0] * c[0]
    for x in c[1:]:
        sq = sq + x * x
    return xp.where(sq > 0, xp.sqrt(xp.where(sq > 0, sq, 1.0)), 0.0)


def _sphere_distance(xp, p, s):
    return _length(xp, p[..., 0], p[..., 1], p[..., 2]) - s[..., 0]


def _box_distance(xp, p, s):
    a, b, c = (xp.abs(p[..., i]) - s[..., i] for i in range(3))
    outside = _length(xp, xp.maximum(a, 0.0), xp.maximum(b, 0.0), xp.maximum(c, 0.0))
    return outside + xp.minimum(xp.maximum(a, xp.maximum(b, c)), 0.0)


def _cylinder_distance(xp, p, s):  # about z: radial and axial excess
    a = _length(xp, p[..., 0], p[..., 1]) - s[..., 0]
    b = xp.abs(p[..., 2]) - s[..., 1]
    return _length(xp, xp.maximum(a, 0.0), xp.maximum(b, 0.0)) + xp.minimum(xp.maximum(a, b), 0.0)


def _grid(half: float, spacing: float) -> np.ndarray:
    """Cell centres covering [-half, half] with cells at most ``spacing`` wide."""
    n = max(1, math.ceil(2 * half / spacing))
    return -half + (np.arange(n) + 0.5) * (2 * half / n)


def _sphere_sample(s: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    r = s[0]  # a Fibonacci lattice
    n = max(8, math.ceil(4 * math.pi * r * r / spacing**2))
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + 5**0.5) * i
    normals = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], 1)
    return r * normals, normals


def _box_sample(s: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    pts, nrm = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        uu, vv = np.meshgrid(_grid(s[u], spacing), _grid(s[v], spacing), indexing="ij")
        for sign in (-1.0, 1.0):
            p = np.zeros((uu.size, 3))
            p[:, u], p[:, v], p[:, axis] = uu.ravel(), vv.ravel(), sign * s[axis]
            n = np.zeros_like(p)
            n[:, axis] = sign
            pts.append(p)
            nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm)


def _cylinder_sample(s: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    r, h = s[0], s[1]  # the side, then the two caps in rings
    n_theta = max(8, math.ceil(2 * math.pi * r / spacing))
    theta = (np.arange(n_theta) + 0.5) * 2 * math.pi / n_theta
    tt, zz = np.meshgrid(theta, _grid(h, spacing), indexing="ij")
    side_n = np.stack([np.cos(tt.ravel()), np.sin(tt.ravel()), np.zeros(tt.size)], 1)
    side_p = side_n * r + np.array([0.0, 0.0, 1.0]) * zz.ravel()[:, None]
    ring_p = []
    n_rings = max(1, math.ceil(r / spacing))
    for k in range(n_rings):
        rho = (k + 0.5) * r / n_rings
        m = max(1, math.ceil(2 * math.pi * rho / spacing))
        a = (np.arange(m) + 0.5) * 2 * math.pi / m
        ring_p.append(np.stack([rho * np.cos(a), rho * np.sin(a)], 1))
    disc = np.concatenate(ring_p)
    pts, nrm = [side_p], [side_n]
    for sign in (-1.0, 1.0):
        pts.append(np.column_stack([disc, np.full(len(disc), sign * h)]))
        nrm.append(np.tile([0.0, 0.0, sign], (len(disc), 1)))
    return np.concatenate(pts), np.concatenate(nrm)


@dataclasses.dataclass(frozen=True)
class Shape:
    """Everything done with one primitive (see the module docstring); sizes in m."""

    size_len: int
    distance: Callable[[Any, Any, Any], Any]
    sample: Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray]]
    bounding_radius: Callable[[np.ndarray], float]
    half_extent: Callable[[np.ndarray], tuple[float, float, float]]  # local bounding box [m]
    mj_geom: str  # a mujoco.mjtGeom member; MuJoCo's size convention is ours
    draw: tuple[str, Callable[[np.ndarray], dict[str, Any]]]  # viser scene method, its kwargs
    # the same distance as a C statement block over ``const double *p`` (local point) and
    # ``const double *s`` (sizes) that returns it: the compiled planner checker's
    # (global_planning/sphere_check.c provides norm3(v) and norm2(a, b))
    c_distance: str


SHAPES: dict[str, Shape] = {
    "sphere": Shape(  # size (radius,)
        1,
        _sphere_distance,
        _sphere_sample,
        lambda s: float(s[0]),
        lambda s: (float(s[0]),) * 3,
        "mjGEOM_SPHERE",
        ("add_icosphere", lambda s: {"radius": float(s[0])}),
        "return norm3(p) - s[0];",
    ),
    "box": Shape(  # size (half_x, half_y, half_z)
        3,
        _box_distance,
        _box_sample,
        lambda s: float(np.linalg.norm(s[:3])),
        lambda s: (float(s[0]), float(s[1]), float(s[2])),
        "mjGEOM_BOX",
        ("add_box", lambda s: {"dimensions": tuple(2 * float(x) for x in s[:3])}),
        "double a = fabs(p[0]) - s[0], b = fabs(p[1]) - s[1], c = fabs(p[2]) - s[2];"
        " double o[3] = {fmax(a, 0.0), fmax(b, 0.0), fmax(c, 0.0)};"
        " return norm3(o) + fmin(fmax(a, fmax(b, c)), 0.0);",
    ),
    "cylinder": Shape(  # size (radius, half_height), about the local z axis
        2,
        _cylinder_distance,
        _cylinder_sample,
        lambda s: float(math.hypot(s[0], s[1])),
        lambda s: (float(s[0]), float(s[0]), float(s[1])),
        "mjGEOM_CYLINDER",
        ("add_cylinder", lambda s: {"radius": float(s[0]), "height": 2 * float(s[1])}),
        "double a = norm2(p[0], p[1]) - s[0], b = fabs(p[2]) - s[1];"
        " return norm2(fmax(a, 0.0), fmax(b, 0.0)) + fmin(fmax(a, b), 0.0);",
    ),
}
SHAPE_NAMES = tuple(SHAPES)  # the index of a shape in ObstacleSet.shape
