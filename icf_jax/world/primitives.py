"""Obstacle primitives for the jitted core: the fixed-capacity :class:`ObstacleSet` of a scene's
obstacles, their motion over time and their exact signed distance (JAX).

The host-side descriptions (:class:`~icf_jax.world.obstacles.Obstacle`, ``Motion``; shapes,
sizes and motions explained there) are stacked into one :class:`ObstacleSet` pytree (padding
rows have ``valid = False``), so scenes with other shapes, sizes or motions of the same
capacity never recompile.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._pytree import PyTree
from .obstacles import MAX_WAYPOINTS, MOTIONS, Motion, Obstacle, ObstacleError
from .shapes import SHAPE_NAMES, SHAPES


def _motion_arrays(m: Motion) -> tuple:
    kind = MOTIONS.index(m.kind)
    times = np.zeros(MAX_WAYPOINTS)
    wps = np.zeros((MAX_WAYPOINTS, 3))
    if m.kind == "waypoints":
        k = len(m.times)
        times[:k] = m.times
        times[k:] = m.times[-1] + 1.0 + np.arange(MAX_WAYPOINTS - k)  # padding: hold last
        wps[:k] = m.positions
        wps[k:] = m.positions[-1]
    return (
        np.asarray(kind),
        np.asarray(m.velocity, dtype=np.float64),
        times,
        wps,
        np.asarray(m.amplitude, dtype=np.float64),
        np.asarray(m.frequency, dtype=np.float64),
        np.asarray(m.phase, dtype=np.float64),
    )


def _motion_eval(pos0, kind, velocity, times, wps, amplitude, frequency, phase, t):
    """Position and velocity at ``t`` of one obstacle (jax.numpy)."""
    xp = jnp
    omega = 2 * np.pi * frequency
    # Piecewise linear through the waypoints, held constant outside [times[0], times[-1]].
    tc = xp.clip(t, times[0], times[-1])
    # the segment: waypoint times at or before tc, counted (searchsorted is a loop of small
    # kernels in every agent step; MAX_WAYPOINTS comparisons fuse into one)
    seg = xp.clip(xp.sum(times <= tc) - 1, 0, MAX_WAYPOINTS - 2)
    dt = times[seg + 1] - times[seg]
    slope = (wps[seg + 1] - wps[seg]) / xp.where(dt > 0, dt, 1.0)
    inside = (t >= times[0]) & (t < times[-1])
    wp_pos = wps[seg] + slope * (tc - times[seg])
    wp_vel = xp.where(inside, slope, 0.0)
    cases_pos = [pos0, pos0 + velocity * t, wp_pos, pos0 + amplitude * xp.sin(omega * t + phase)]
    cases_vel = [0.0 * pos0, velocity, wp_vel, amplitude * omega * xp.cos(omega * t + phase)]
    pos = xp.select([kind == i for i in range(4)], cases_pos)
    vel = xp.select([kind == i for i in range(4)], cases_vel)
    return pos, vel


class ObstacleSet(PyTree):
    """A fixed-capacity set of obstacles for the jitted core (rows beyond the scene are padding)."""

    shape: Int[Array, " n"]
    size: Float[Array, "n 3"]
    pos0: Float[Array, "n 3"]
    rot: Float[Array, "n 3 3"]
    valid: Bool[Array, " n"]
    motion_kind: Int[Array, " n"]
    velocity: Float[Array, "n 3"]
    wp_times: Float[Array, "n k"]
    wp_pos: Float[Array, "n k 3"]
    amplitude: Float[Array, "n 3"]
    frequency: Float[Array, " n"]
    phase: Float[Array, " n"]

    @property
    def capacity(self) -> int:
        return int(self.shape.shape[0])


# Obstacle capacity in blocks of this many rows: scenes of 1-4 obstacles share their compiled
# programs (a new count recompiled ~15 programs of a CFP run, ~36 s on a 2-core VM). Padding rows
# are masked everywhere and random draws are per row (partitionable threefry), so a run is the
# same at any capacity up to float rounding (tests/test_world.py).
OBSTACLE_BLOCK = 4


def obstacle_capacity(count: int) -> int:
    """Rows of the obstacle set of a scene of ``count`` obstacles: a multiple of
    :data:`OBSTACLE_BLOCK`, at least one block."""
    return max(OBSTACLE_BLOCK, -(-count // OBSTACLE_BLOCK) * OBSTACLE_BLOCK)


def stack_obstacles(
    obstacles: Sequence[Obstacle], capacity: int | None = None, dtype: type = jnp.float32
) -> ObstacleSet:
    """Stack obstacles into an :class:`ObstacleSet` of ``capacity`` rows (default:
    :func:`obstacle_capacity`)."""
    n = len(obstacles)
    capacity = obstacle_capacity(n) if capacity is None else capacity
    if capacity < max(n, 1):
        raise ObstacleError(f"{n} obstacles do not fit a capacity of {capacity}")
    size = np.zeros((capacity, 3))
    pos = np.zeros((capacity, 3))
    rot = np.tile(np.eye(3), (capacity, 1, 1))
    shape = np.zeros(capacity, dtype=np.int32)
    motion = [_motion_arrays(Motion())] * capacity
    size[:, 0] = 1e-3  # padding: tiny spheres far away, masked by `valid`
    pos[:] = 1e3
    for i, ob in enumerate(obstacles):
        shape[i] = SHAPE_NAMES.index(ob.shape)
        size[i, : len(ob.size)] = ob.size
        pos[i] = ob.pos
        rot[i] = ob.rot
        motion[i] = _motion_arrays(ob.motion)
    fields = [np.stack([m[k] for m in motion]) for k in range(7)]

    def f(x: np.ndarray) -> Array:
        return jnp.asarray(x, dtype=dtype)

    return ObstacleSet(
        shape=jnp.asarray(shape),
        size=f(size),
        pos0=f(pos),
        rot=f(rot),
        valid=jnp.arange(capacity) < n,
        motion_kind=jnp.asarray(fields[0], dtype=jnp.int32),
        velocity=f(fields[1]),
        wp_times=f(fields[2]),
        wp_pos=f(fields[3]),
        amplitude=f(fields[4]),
        frequency=f(fields[5]),
        phase=f(fields[6]),
    )


def obstacle_states(
    obs: ObstacleSet, t: Float[ArrayLike, ""]
) -> tuple[Float[Array, "n 3"], Float[Array, "n 3"]]:
    """World positions and linear velocities of all obstacles at time ``t`` [s] (jittable)."""

    t = jnp.asarray(t, dtype=obs.pos0.dtype)

    def one(pos0, kind, vel, times, wps, amp, freq, phase):
        return _motion_eval(pos0, kind, vel, times, wps, amp, freq, phase, t)

    return jax.vmap(one)(
        obs.pos0,
        obs.motion_kind,
        obs.velocity,
        obs.wp_times,
        obs.wp_pos,
        obs.amplitude,
        obs.frequency,
        obs.phase,
    )


def _distance(shape: Array, size: Array, pos: Array, rot: Array, point: Array) -> Array:
    """Signed distance of ``point`` to a primitive, broadcast over leading axes: the shape's
    entry of ``shapes.SHAPES`` on rot^T (point - pos), written as multiply-adds (a 3x3 product
    per pair would be a dot kernel of its own, unfused) of point - pos's components, each
    formed on its own: formed as one (..., 3) difference and sliced, it kept XLA's GPU compiler
    from fusing the distances into the reduction that takes their minimum, and every (agent,
    step, obstacle, sphere) distance's terms were written out and read back
    (docs/benchmarks.md)."""
    d = [point[..., k] - pos[..., k] for k in range(3)]
    local = jnp.stack([sum(rot[..., k, i] * d[k] for k in range(3)) for i in range(3)], axis=-1)
    cases = [SHAPES[name].distance(jnp, local, size) for name in SHAPE_NAMES]
    return jnp.select([shape == i for i in range(len(SHAPE_NAMES))], cases, cases[-1])


@jax.jit
def signed_distance(
    shape: Int[ArrayLike, ""],
    size: Float[ArrayLike, " 3"],
    pos: Float[ArrayLike, " 3"],
    rot: Float[ArrayLike, "3 3"],
    point: Float[ArrayLike, " 3"],
) -> Float[Array, ""]:
    """Exact signed distance [m] from ``point`` to one primitive (negative inside)."""
    return _distance(*(jnp.asarray(x) for x in (shape, size, pos, rot, point)))


@jax.jit
def scene_signed_distance(
    obs: ObstacleSet, positions: Float[Array, "n 3"], points: Float[Array, "m 3"]
) -> Float[Array, "m n"]:
    """Signed distance of every point to every obstacle (``+inf`` for padding rows)."""
    dist = _distance(obs.shape, obs.size, positions, obs.rot, points[:, None])  # (m, n)
    return jnp.where(obs.valid[None, :], dist, jnp.inf)
