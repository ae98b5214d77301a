"""Validity of joint configurations: the robot's collision spheres against static primitives.

Three paths over the same geometry (the robot's sphere geoms, the primitives at fixed positions):

- the compiled checker (:mod:`~icf_jax.global_planning.native`, C through ctypes): the planner's
  :meth:`SphereValidity.valid`, :meth:`~SphereValidity.clearance` and whole motions
  (:attr:`SphereValidity.native`), where a C compiler is available;
- :meth:`SphereValidity.valid_mujoco` — MuJoCo's C collision pipeline (``mj_kinematics`` +
  ``mj_collision``, broad phase and sphere-primitive narrow phase) on a model where only
  robot-sphere/obstacle pairs can collide and the obstacles carry the margin, so a contact exists
  exactly when a sphere is within ``margin`` of an obstacle: ``valid`` without a compiler, and
  the reference the compiled checker is tested against;
- :func:`primitive_distance` — a NumPy signed-distance function of every sphere to every
  primitive, vectorised over spheres, obstacles and configurations: ``clearance`` without a
  compiler (tested against the JAX SDF and the judge).

:class:`MapValidity` makes the same checks against a sensed :class:`~icf_jax.world.
distance_map.DistanceMap` (a run with cameras): sphere centres by ``mj_kinematics``, distances
by the map's trilinear lookup.

Used by the OMPL worker process, which imports neither JAX nor OMPL from here (tested).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from ..robot.source import RobotSource
from ..world.map_lookup import (
    CORNERS,
    block_estimate,
    corner_cells,
    estimate_bounds,
    grouped_estimate,
    mover_distance,
    tangent_planes,
)
from ..world.obstacles import Motion, Obstacle
from ..world.shapes import SHAPES
from . import native

if TYPE_CHECKING:
    from ..world.distance_map import DistanceMap


def primitive_distance(
    shape: np.ndarray, size: np.ndarray, pos: np.ndarray, rot: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """Signed distance [m] of ``points`` (m, 3) to primitives (n,): (m, n), negative inside.

    ``shape`` holds a ``shapes.SHAPES`` name per primitive, ``size`` (n, 3) its sizes (zero-padded),
    ``rot`` (n, 3, 3) the world-from-local rotations; the shape's distance of the table.
    """
    # local coordinates R^T (p - c) as row vectors: (p - c) R, one matmul per obstacle
    local = np.matmul(points[None, :, :] - pos[:, None, :], rot).transpose(1, 0, 2)
    out = np.empty(local.shape[:2])
    for kind, entry in SHAPES.items():
        j = np.flatnonzero(shape == kind)
        if len(j):
            out[:, j] = entry.distance(np, local[:, j], size[j])
    return out


class SphereValidity:
    """Clearance [m] between the robot's collision spheres and static obstacles."""

    def __init__(
        self, robot: RobotSource, obstacles: Sequence[Obstacle], margin: float = 0.0
    ) -> None:
        from ..world.mujoco_scene import Judge

        judge = Judge(robot, [dataclasses.replace(ob, motion=Motion()) for ob in obstacles])
        self.mj, self.data = judge.mj, judge.data
        sphere = int(mujoco.mjtGeom.mjGEOM_SPHERE)
        self.spheres = np.array(
            [g for g in judge.robot_geoms if int(self.mj.geom_type[g]) == sphere], dtype=int
        )
        self.radius = self.mj.geom_size[self.spheres, 0].copy()
        self.margin = float(margin)
        self.shape = np.array([ob.shape for ob in obstacles])
        size = np.zeros((len(obstacles), 3))
        for j, ob in enumerate(obstacles):
            size[j, : len(ob.size)] = ob.size
        self.size = size
        self.pos = np.array([ob.pos for ob in obstacles], dtype=float).reshape(-1, 3)
        self.rot = np.array([ob.rot for ob in obstacles], dtype=float).reshape(-1, 3, 3)
        self._checks = 0
        # collision filter: robot spheres (contype 1) against obstacles (conaffinity 1) only
        m = self.mj
        m.geom_contype[:] = 0
        m.geom_conaffinity[:] = 0
        m.geom_contype[self.spheres] = 1
        obstacle_geoms = judge.obstacle_geoms
        m.geom_conaffinity[obstacle_geoms] = 1
        m.geom_margin[obstacle_geoms] = self.margin
        m.geom_margin[self.spheres] = 0.0
        self._nq = m.nq
        lib = native.library()
        self.native: native.SphereChecker | None = None
        if lib is not None:
            self.native = native.SphereChecker(
                lib, m, self.spheres, m.nq, self.shape, size, self.pos, self.rot, self.margin
            )

    @property
    def checks(self) -> int:
        """States checked so far (by any path, motions' states included)."""
        return self._checks + (self.native.checks if self.native is not None else 0)

    def sphere_centres(self, q: np.ndarray) -> np.ndarray:
        self.data.qpos[: len(q)] = q
        mujoco.mj_kinematics(self.mj, self.data)
        return self.data.geom_xpos[self.spheres]

    def clearance(self, q: np.ndarray) -> float:
        """Minimum over spheres and obstacles of (signed distance - radius); inf without any."""
        if len(self.shape) == 0:
            self._checks += 1
            return float("inf")
        if self.native is not None:
            return self.native.clearance(q)
        self._checks += 1
        centres = self.sphere_centres(np.asarray(q, dtype=float))
        d = primitive_distance(self.shape, self.size, self.pos, self.rot, centres)
        return float(np.min(d - self.radius[:, None]))

    def clearance_batch(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`clearance` of many configurations (k, n) at once: (k,)."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        if len(self.shape) == 0:
            self._checks += len(qs)
            return np.full(len(qs), np.inf)
        if self.native is not None:
            return self.native.clearance_batch(qs)
        self._checks += len(qs)
        centres = np.stack([self.sphere_centres(q).copy() for q in qs])  # (k, s, 3)
        k, s = centres.shape[:2]
        d = primitive_distance(self.shape, self.size, self.pos, self.rot, centres.reshape(-1, 3))
        return np.min((d.reshape(k, s, -1) - self.radius[None, :, None]).reshape(k, -1), axis=1)

    def valid(self, q: np.ndarray) -> bool:
        """True if every sphere is more than ``margin`` from every obstacle."""
        if self.native is not None:
            return self.native.valid(q)
        return self.valid_mujoco(q)

    def valid_mujoco(self, q: np.ndarray) -> bool:
        """:meth:`valid` through MuJoCo's collision pipeline (no compiler needed)."""
        self._checks += 1
        self.data.qpos[: self._nq] = q
        mujoco.mj_kinematics(self.mj, self.data)
        mujoco.mj_collision(self.mj, self.data)
        return int(self.data.ncon) == 0


@dataclasses.dataclass(frozen=True, eq=False)
class MapSnapshot:
    """A sensed :class:`~icf_jax.world.distance_map.DistanceMap` at its frame's time, in NumPy
    (float64): what a plan request carries to the worker (picklable, no JAX)."""

    near: np.ndarray  # (nx, ny, nz, 3) [m], float32 (the map's own precision: half the bytes)
    origin: tuple[float, float, float]
    cell: float
    mover_pos: np.ndarray  # (k, 3) [m]
    mover_half: np.ndarray  # (k, 3) [m]
    mover_radius: np.ndarray  # (k,) [m], -inf for padding

    @classmethod
    def of(cls, dm: Any) -> MapSnapshot:
        """The snapshot of a map (a ``DistanceMap``, on any device, or a snapshot)."""
        return cls(
            np.asarray(dm.near, dtype=np.float32),
            tuple(float(x) for x in dm.origin),  # type: ignore[arg-type]
            float(dm.cell),
            np.asarray(dm.mover_pos, dtype=np.float64).reshape(-1, 3),
            np.asarray(dm.mover_half, dtype=np.float64).reshape(-1, 3),
            np.asarray(dm.mover_radius, dtype=np.float64).reshape(-1),
        )


def map_distance_np(dm: Any, x: np.ndarray) -> np.ndarray:
    """:func:`~icf_jax.world.distance_map.map_distance` at the frame's time in NumPy (float64),
    of a :class:`MapSnapshot` or a ``DistanceMap`` at points ``x`` (m, 3) [m]: (m,), for the
    planner's validity (a snapshot: movers where the frame saw them; no jaxtyping here, whose
    array types import JAX)."""
    xs = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    centres, p = _cells(dm, xs)
    return np.minimum(block_estimate(centres, p, xs, dm.cell, np), _movers(dm, xs))


def map_clearance_np(dm: Any, x: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``min over s of (map_distance_np(dm, x[k, s]) - radius[s])`` of spheres ``x`` (k, s, 3)
    [m]: (k,) [m]. A validity check's cost is per-call overhead on ~60 spheres, most far from
    the nearest one: the cells' grouping (:func:`~icf_jax.world.map_lookup.grouped_estimate`)
    runs only for the spheres whose lower bound could be the minimum."""
    xs = np.asarray(x, dtype=np.float64)
    k, s = xs.shape[:2]
    flat_x = xs.reshape(-1, 3)
    centres, p = _cells(dm, flat_x)
    n, height, point, aimed = tangent_planes(centres, p, flat_x, dm.cell, np)
    low, cap = estimate_bounds(height, point, aimed, np)
    movers = _movers(dm, flat_x)
    r = np.tile(np.asarray(radius, dtype=np.float64), k)
    low, cap = np.minimum(low, movers) - r, np.minimum(cap, movers) - r
    bound = cap.reshape(k, s).min(axis=1)
    maybe = np.flatnonzero(low <= np.repeat(bound, s))
    value = np.full(k * s, np.inf)
    est = grouped_estimate(p[maybe], n[maybe], height[maybe], point[maybe], aimed[maybe], np)
    value[maybe] = np.minimum(est, movers[maybe]) - r[maybe]
    return value.reshape(k, s).min(axis=1)


def _cells(dm: Any, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The centres and points (m, 8, 3) of the 8 cells around each query (m, 3), gathered
    through flat indices (one gather: per-call overhead is a validity check's cost)."""
    near = np.asarray(dm.near)
    n = np.array(near.shape[:3])
    i0 = corner_cells(n, dm.origin, dm.cell, xs, np)
    strides = np.array([n[1] * n[2], n[2], 1])
    flat = (i0 @ strides)[:, None] + CORNERS @ strides  # (m, 8)
    p = near.reshape(-1, 3)[flat].astype(np.float64)
    first = np.asarray(dm.origin) + (i0 + 0.5) * dm.cell  # the lower corner cell's centre
    return first[:, None] + dm.cell * CORNERS, p


def _movers(dm: Any, xs: np.ndarray) -> np.ndarray:
    """Distance (m,) [m] of queries ``xs`` to the nearest mover where the frame saw it (inf
    without one)."""
    radius = np.asarray(dm.mover_radius, dtype=np.float64)
    live = np.isfinite(radius)
    if not live.any():
        return np.full(len(xs), np.inf)
    centre = np.asarray(dm.mover_pos, dtype=np.float64)[live]
    half = np.asarray(dm.mover_half, dtype=np.float64)[live]
    return mover_distance(xs, centre, half, radius[live], np)


_ROBOT_ONLY: dict[RobotSource, SphereValidity] = {}


class MapValidity:
    """:class:`SphereValidity`'s checks against a sensed distance map instead of primitives."""

    def __init__(
        self, robot: RobotSource, sensed: MapSnapshot | DistanceMap, margin: float = 0.0
    ) -> None:
        kin = _ROBOT_ONLY.get(robot)
        if kin is None:  # the robot's MuJoCo model, compiled once per process
            _ROBOT_ONLY.clear()
            kin = _ROBOT_ONLY[robot] = SphereValidity(robot, ())
        self._kin, self.mj = kin, kin.mj
        self.sensed = MapSnapshot.of(sensed)  # NumPy float64 once, not at every check
        self.radius, self.margin = kin.radius, float(margin)
        self.checks = 0
        self.native = None  # no compiled checker against maps (yet)

    def clearance(self, q: np.ndarray) -> float:
        """Minimum over spheres of (map distance - radius) [m]."""
        self.checks += 1
        centres = self._kin.sphere_centres(np.asarray(q, dtype=float))
        return float(map_clearance_np(self.sensed, centres[None], self.radius)[0])

    def clearance_batch(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`clearance` of many configurations (k, n) at once: (k,)."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        self.checks += len(qs)
        centres = np.stack([self._kin.sphere_centres(q).copy() for q in qs])  # (k, s, 3)
        return map_clearance_np(self.sensed, centres, self.radius)

    def valid(self, q: np.ndarray) -> bool:
        """True if every sphere is more than ``margin`` from the sensed voxels."""
        return self.clearance(q) > self.margin
