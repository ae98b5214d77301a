"""Field-vector heuristics: which way around each obstacle a control point should be steered.

A field vector b of a (control point, obstacle) pair sets the current c = n x b on the
obstacle's surface; b = t x n makes the current run along the unit tangent t. Every heuristic
picks t in the tangent plane at the obstacle's point closest to the control point (normal n):

- ``goal``: the goal direction's tangential part;
- ``obstacle``: away from the nearest other obstacle (the tangential part of the vector from that
  obstacle's closest point to this one's);
- ``goal_obstacle``: the sum of the two unit tangents;
- ``velocity``: the tangential part of the control point's velocity relative to the obstacle
  (Ataka et al.);
- ``goal_line``: toward the start-goal line (the tangential part of the vector from the closest
  point to its projection on the line);
- ``random``: b = normalize(g x u) with g the goal direction and u uniform on the sphere.

Where the chosen direction has no tangential part (or, for ``obstacle``, there is no other
obstacle), the goal direction's tangent is used, then any tangent; obstacles without points get
b = +z. Every result is a unit vector.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..world.cloud import PointCloud
from .circular import safe_norm, safe_unit

HEURISTICS = ("goal", "obstacle", "goal_obstacle", "velocity", "goal_line", "random")


def _tangential(v: Array, n: Array) -> Array:
    return v - jnp.dot(v, n) * n


def _any_tangent(n: Array) -> Array:
    e = jnp.eye(3, dtype=n.dtype)[jnp.argmin(jnp.abs(n))]
    return jnp.cross(n, e)


def _field_from_tangent(t: Array, n: Array, fallback: Array) -> Array:
    """b = t x n (unit), with ``fallback`` then any tangent where t has no tangential part."""
    t = _tangential(t, n)
    fb = _tangential(fallback, n)
    t = jnp.where(safe_norm(t) > 1e-6, t, jnp.where(safe_norm(fb) > 1e-6, fb, _any_tangent(n)))
    return safe_unit(jnp.cross(t, n))


def _closest_per_obstacle(cloud: PointCloud, x: Array, num_obstacles: int):
    dist = jnp.where(cloud.valid, safe_norm(cloud.points - x), jnp.inf)
    masked = jnp.where(cloud.obstacle_id[None] == jnp.arange(num_obstacles)[:, None], dist, jnp.inf)
    k = jnp.argmin(masked, axis=1)
    found = jnp.isfinite(masked[jnp.arange(num_obstacles), k])
    return cloud.points[k], cloud.normals[k], cloud.velocities[k], found


@partial(jax.jit, static_argnames=("heuristic", "num_obstacles"))
def field_vectors(
    heuristic: str,
    cloud: PointCloud,
    x: Float[Array, " 3"],
    xd: Float[Array, " 3"],
    goal: Float[Array, " 3"],
    start: Float[Array, " 3"],
    num_obstacles: int,
    key: Array | None = None,
) -> Float[Array, "num_obstacles 3"]:
    """Field vectors of one control point at ``x`` (velocity ``xd``) for every obstacle.

    ``goal`` and ``start`` are end-effector positions (the goal direction is ``goal - x``);
    ``key`` is needed by ``random``.
    """
    if heuristic not in HEURISTICS:
        raise ValueError(f"unknown heuristic {heuristic!r}; expected one of {HEURISTICS}")
    points, normals, velocities, found = _closest_per_obstacle(cloud, x, num_obstacles)
    goal_dir = goal - x
    if heuristic == "random":
        if key is None:
            raise ValueError("the random heuristic needs a PRNG key")
        u = jax.random.normal(key, (num_obstacles, 3), dtype=x.dtype)
        b = safe_unit(jnp.cross(goal_dir[None], u))
        b = jnp.where(safe_norm(b)[:, None] > 0.5, b, jax.vmap(_any_tangent)(normals))
    else:
        # the nearest other obstacle of each obstacle (by closest-point distance)
        gaps = safe_norm(points[:, None] - points[None])
        other_ok = found[None] & ~jnp.eye(num_obstacles, dtype=bool)
        other = jnp.argmin(jnp.where(other_ok, gaps, jnp.inf), axis=1)
        away = jnp.where(jnp.any(other_ok, axis=1)[:, None], points - points[other], 0.0)
        line = goal - start
        s = jnp.clip(jnp.dot(points - start, line) / jnp.maximum(jnp.dot(line, line), 1e-12), 0, 1)
        to_line = start + s[:, None] * line - points

        def one(n, away, to_line, vel):
            t_goal = safe_unit(_tangential(goal_dir, n))
            t_away = safe_unit(_tangential(away, n))
            t = {
                "goal": goal_dir,
                "obstacle": away,
                "goal_obstacle": t_goal + t_away,
                "velocity": xd - vel,
                "goal_line": to_line,
            }[heuristic]
            return _field_from_tangent(t, n, goal_dir)

        b = jax.vmap(one)(normals, away, to_line, velocities)
    return jnp.where(found[:, None], b, jnp.array([0.0, 0.0, 1.0], dtype=x.dtype))


def goal_heuristic(
    cloud: PointCloud, x: Float[Array, " 3"], goal_dir: Float[Array, " 3"], num_obstacles: int
) -> Float[Array, "num_obstacles 3"]:
    """``field_vectors("goal", ...)`` for a goal direction (kept for the cf-fixed method)."""
    zeros = jnp.zeros(3, x.dtype)
    return field_vectors("goal", cloud, x, zeros, x + goal_dir, x, num_obstacles)
