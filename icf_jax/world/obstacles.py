"""Obstacle descriptions, host side and without JAX: :class:`Obstacle` (shape, size, pose,
motion; validated, one-line errors naming the field) and :class:`Motion`.

Sizes (m): sphere ``(radius,)``; box ``(half_x, half_y, half_z)``; cylinder ``(radius,
half_height)`` about the local z axis (MuJoCo's convention). Orientation is a unit quaternion
``(w, x, y, z)``. Obstacles translate but do not rotate.

Motions: ``static``; ``constant`` velocity ``v`` (p(t) = p0 + v t); ``waypoints`` (piecewise
linear through ``positions`` at ``times``, held at the ends); ``sinusoid``
(p(t) = p0 + A sin(2 pi f t + phase)).

The jitted core's form of a scene's obstacles is :class:`~icf_jax.world.primitives.ObstacleSet`;
this module stays JAX-free so that the OMPL worker process can read obstacles without JAX.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .shapes import SHAPE_NAMES, SHAPES

MOTIONS = ("static", "constant", "waypoints", "sinusoid")
MAX_WAYPOINTS = 8


class ObstacleError(ValueError):
    """Invalid obstacle description; the message names the field."""


def _vec(value: object, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ObstacleError(
            f"{what}: expected {n} finite numbers, got {np.asarray(value).tolist()}"
        )
    return arr


@dataclasses.dataclass(frozen=True)
class Motion:
    """How an obstacle's position changes with time (see the module docstring)."""

    kind: str = "static"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    times: tuple[float, ...] = ()
    positions: tuple[tuple[float, float, float], ...] = ()
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency: float = 0.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in MOTIONS:
            raise ObstacleError(f"motion kind {self.kind!r} unknown; expected one of {MOTIONS}")
        _vec(self.velocity, 3, "motion velocity [m/s]")
        _vec(self.amplitude, 3, "motion amplitude [m]")
        if not (math.isfinite(self.frequency) and self.frequency >= 0):
            raise ObstacleError(f"motion frequency {self.frequency} must be finite and >= 0 [Hz]")
        if self.kind == "waypoints":
            times = np.asarray(self.times, dtype=np.float64)
            if not 1 <= len(times) <= MAX_WAYPOINTS or len(self.positions) != len(times):
                raise ObstacleError(
                    f"waypoints: need 1 to {MAX_WAYPOINTS} times with one position each, got "
                    f"{len(times)} times and {len(self.positions)} positions"
                )
            if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
                raise ObstacleError(f"waypoint times {times.tolist()} must increase strictly")
            for i, p in enumerate(self.positions):
                _vec(p, 3, f"waypoint position {i} [m]")

    @staticmethod
    def constant(velocity: Sequence[float]) -> Motion:
        return Motion("constant", velocity=tuple(float(v) for v in velocity))  # type: ignore[arg-type]

    @staticmethod
    def sinusoid(amplitude: Sequence[float], frequency: float, phase: float = 0.0) -> Motion:
        amp = tuple(float(a) for a in amplitude)
        return Motion("sinusoid", amplitude=amp, frequency=frequency, phase=phase)  # type: ignore[arg-type]

    @staticmethod
    def waypoints(times: Sequence[float], positions: Sequence[Sequence[float]]) -> Motion:
        pos = tuple(tuple(float(c) for c in p) for p in positions)
        return Motion("waypoints", times=tuple(float(t) for t in times), positions=pos)  # type: ignore[arg-type]


@dataclasses.dataclass(frozen=True)
class Obstacle:
    """One primitive obstacle: ``shape`` a key of ``shapes.SHAPES``, ``size`` as its entry says,
    pose, motion."""

    shape: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    motion: Motion = Motion()
    name: str = ""

    def __post_init__(self) -> None:
        label = f"obstacle {self.name!r}" if self.name else "obstacle"
        if self.shape not in SHAPES:
            raise ObstacleError(
                f"{label}: unknown primitive type {self.shape!r}; expected one of {SHAPE_NAMES}"
            )
        size = _vec(self.size, SHAPES[self.shape].size_len, f"{label} {self.shape} size [m]")
        if np.any(size <= 0):
            raise ObstacleError(f"{label}: {self.shape} size {size.tolist()} must be positive [m]")
        _vec(self.pos, 3, f"{label} position [m]")
        quat = _vec(self.quat, 4, f"{label} orientation quaternion (w, x, y, z)")
        if abs(np.linalg.norm(quat) - 1.0) > 1e-3:
            raise ObstacleError(f"{label}: quaternion {quat.tolist()} is not unit length")

    @property
    def rot(self) -> np.ndarray:
        """``R_world_obstacle`` (3x3)."""
        return quat_to_rot(np.asarray(self.quat))

    @property
    def bounding_radius(self) -> float:
        return SHAPES[self.shape].bounding_radius(np.asarray(self.size, dtype=np.float64))

    def position_at(self, t: float) -> np.ndarray:
        """World position of the obstacle's centre at time ``t`` [s] (host side, NumPy)."""
        m, p0 = self.motion, np.asarray(self.pos, dtype=np.float64)
        if m.kind == "static":
            return p0
        if m.kind == "constant":
            return p0 + np.asarray(m.velocity) * t
        if m.kind == "sinusoid":
            return p0 + np.asarray(m.amplitude) * math.sin(2 * math.pi * m.frequency * t + m.phase)
        wps = np.asarray(m.positions)
        return np.array([np.interp(t, m.times, wps[:, k]) for k in range(3)])


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
