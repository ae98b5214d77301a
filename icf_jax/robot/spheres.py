"""Collision spheres generated from a robot's collision geometry (a sphere cover).

The controllers, the agents and the planner's validity see a robot as spheres. A model written
with capsules, cylinders, boxes, ellipsoids or meshes gets them from :func:`cover_spec`: every
colliding geom that is not a sphere is replaced, for collision, by spheres that contain it, and
is kept as a visual geom (contype and conaffinity 0). The spheres reach at most ``tolerance``
[m] beyond a capsule, beyond a cylinder's curved side and beyond a box's two largest faces; at a
cylinder's flat ends and a box's rim, up to their radius. Covers, in the geom's frame:

- capsule / cylinder (radius r, half length h, z axis): spheres of radius R = r + tolerance on
  the axis from -h to h, at most 2 sqrt(R^2 - r^2) apart, so the solid between two neighbours
  lies in their union (a cylinder's flat ends are covered by the end spheres, which reach R
  beyond them);
- box (half extents, the smallest c): spheres of radius R = c + tolerance centred on the
  mid-plane over a grid of square cells of side sqrt(2 (R^2 - c^2)): each holds its cell's
  column through the box;
- ellipsoid: the box of its half axes; mesh: the box of its axis-aligned bounds in the geom
  frame (MuJoCo's ``geom_aabb``).

:func:`cover_file` writes such a model to a new MJCF, for a user's own MJCF or URDF.
"""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np

_T = mujoco.mjtGeom
_ROUND = {int(_T.mjGEOM_CAPSULE), int(_T.mjGEOM_CYLINDER)}
_BOXLIKE = {int(_T.mjGEOM_BOX), int(_T.mjGEOM_ELLIPSOID), int(_T.mjGEOM_MESH)}
MAX_SPHERES_PER_GEOM = 400


def _axis_cover(r: float, h: float, tol: float) -> tuple[np.ndarray, float]:
    big = r + tol
    gap = 2 * math.sqrt(big * big - r * r)
    n = max(1, math.ceil(2 * h / gap) + 1) if h > 0 else 1
    z = np.linspace(-h, h, n) if n > 1 else np.zeros(1)
    return np.stack([np.zeros(n), np.zeros(n), z], axis=1), big


def _box_cover(half: np.ndarray, tol: float) -> tuple[np.ndarray, float]:
    thin = int(np.argmin(half))
    c = float(half[thin])
    big = c + tol
    cell = math.sqrt(2 * (big * big - c * c))
    axes = [a for a in range(3) if a != thin]
    grids = []
    for a in axes:
        n = max(1, math.ceil(2 * half[a] / cell))
        grids.append(-half[a] + (np.arange(n) + 0.5) * (2 * half[a] / n))
    u, v = np.meshgrid(*grids, indexing="ij")
    centres = np.zeros((u.size, 3))
    centres[:, axes[0]], centres[:, axes[1]] = u.ravel(), v.ravel()
    return centres, big


def geom_cover(mj: mujoco.MjModel, g: int, tolerance: float) -> tuple[np.ndarray, float]:
    """Centres (k, 3) in geom ``g``'s frame and the common radius [m] of spheres containing it."""
    kind, size = int(mj.geom_type[g]), np.asarray(mj.geom_size[g], dtype=np.float64)
    if kind in _ROUND:
        centres, radius = _axis_cover(float(size[0]), float(size[1]), tolerance)
    elif kind in _BOXLIKE:
        aabb = np.asarray(mj.geom_aabb[g], dtype=np.float64)  # centre (3), half sizes (3)
        half = size if kind != int(_T.mjGEOM_MESH) else aabb[3:]
        centres, radius = _box_cover(np.maximum(half, 1e-4), tolerance)
        if kind == int(_T.mjGEOM_MESH):
            centres = centres + aabb[:3]
    else:
        name = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
        raise ValueError(f"cannot cover geom {name!r} of type {kind} with spheres")
    if len(centres) > MAX_SPHERES_PER_GEOM:
        raise ValueError(
            f"geom {g} needs {len(centres)} spheres at tolerance {tolerance} m (more than "
            f"{MAX_SPHERES_PER_GEOM}); use a larger tolerance"
        )
    return centres, radius


def cover_spec(spec: mujoco.MjSpec, tolerance: float = 0.01) -> mujoco.MjSpec:
    """``spec`` with every colliding non-sphere geom of its bodies covered by sphere geoms (see
    the module docstring); the covered geoms stay as visuals. Returns ``spec`` itself."""
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"sphere cover tolerance = {tolerance}; expected a positive length [m]")
    mj = spec.compile()
    geoms = list(spec.geoms)
    if len(geoms) != mj.ngeom:
        raise ValueError(f"spec has {len(geoms)} geoms, its model {mj.ngeom}")
    for g, geom in enumerate(geoms):
        kind = int(mj.geom_type[g])
        if kind == int(_T.mjGEOM_SPHERE) or not (mj.geom_contype[g] or mj.geom_conaffinity[g]):
            continue
        if kind == int(_T.mjGEOM_PLANE) or kind == int(_T.mjGEOM_HFIELD):
            continue
        centres, radius = geom_cover(mj, g, tolerance)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, mj.geom_quat[g])
        in_body = mj.geom_pos[g] + centres @ rot.reshape(3, 3).T
        body = spec.bodies[int(mj.geom_bodyid[g])]
        for c in in_body:
            body.add_geom(
                type=_T.mjGEOM_SPHERE,
                size=[radius, 0.0, 0.0],
                pos=c,
                contype=int(mj.geom_contype[g]),
                conaffinity=int(mj.geom_conaffinity[g]),
                rgba=[0.9, 0.9, 0.92, 0.0],
                group=3,
            )
        geom.contype, geom.conaffinity = 0, 0
    return spec


def cover_file(
    src: str | os.PathLike[str], dst: str | os.PathLike[str], tolerance: float = 0.01
) -> int:
    """Write ``src`` (MJCF or URDF) with :func:`cover_spec`'s spheres as the MJCF ``dst``;
    returns the number of collision spheres."""
    from .source import load_mjspec

    spec = cover_spec(load_mjspec(src), tolerance)
    xml = spec.to_xml()
    with open(dst, "w") as f:
        f.write(xml)
    mj = spec.compile()
    return int(
        sum(
            1
            for g in range(mj.ngeom)
            if int(mj.geom_type[g]) == int(_T.mjGEOM_SPHERE)
            and (mj.geom_contype[g] or mj.geom_conaffinity[g])
        )
    )
