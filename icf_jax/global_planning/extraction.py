"""Information extraction: a joint path -> field vectors b_ij (paper Algorithms 1 and 2).

The joint path becomes a Cartesian trajectory x_i(t) of every control point i (end effector
first; batched forward kinematics). For every obstacle j the distance of x_i(t) to the obstacle
is the distance to its closest cloud point. Then, per (i, j):

- Algorithm 1: tau = the step closest to obstacle j; v_c = x(tau+1) - x(tau-1) (one-sided at an
  end of the path); d_c = closest point - x(tau); b = normalize(d_c x v_c).
- Algorithm 2: tau_min, tau_max = first and last step within radius r of obstacle j;
  tau = floor((tau_min + tau_max) / 2); v_in = x(tau_min) - x(tau), v_out = x(tau_max) - x(tau);
  b = normalize(v_in x v_out).

Both give the direction that makes the circular field's current c = n x b run the way the path
went around the obstacle. Degenerate cases are flagged ``valid = False`` with b = 0: the
obstacle has no points; the cross product vanishes (the path heads straight at the obstacle, or
is straight through the r-ball); for Algorithm 2 also fewer than two steps within r. The ICF
planner then falls back: Algorithm 2 -> Algorithm 1 -> the current best agent's b_ij.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._pytree import PyTree
from ..fields.circular import safe_norm
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from ..world.cloud import PointCloud

PARALLEL = 0.1  # |a x b| < 0.1 |a||b| (within ~6 deg) counts as parallel: at cloud resolution
# the side such a cross product picks is noise


class Extraction(PyTree):
    """Field vectors of one joint path; rows: end effector, then body control points."""

    cp_paths: Float[Array, "t k1 3"]  # Cartesian trajectories of the control points [m]
    b1: Float[Array, "k1 num_obstacles 3"]  # Algorithm 1 (unit, or 0 where not valid)
    valid1: Bool[Array, "k1 num_obstacles"]
    b2: Float[Array, "k1 num_obstacles 3"]  # Algorithm 2 (unit, or 0 where not valid)
    valid2: Bool[Array, "k1 num_obstacles"]


def _normalized_cross(a: Array, b: Array) -> tuple[Array, Array]:
    c = jnp.cross(a, b)
    n = safe_norm(c)
    scale = safe_norm(a) * safe_norm(b)
    ok = (scale > 1e-12) & (n > PARALLEL * scale)
    return jnp.where(ok, c / jnp.where(ok, n, 1.0), 0.0), ok


def algorithm1(
    x: Float[Array, "t 3"], dist: Float[Array, " t"], closest: Float[Array, "t 3"]
) -> tuple[Float[Array, " 3"], Bool[Array, ""]]:
    """Algorithm 1 for one control point and one obstacle (``dist``/``closest``: per step)."""
    t = x.shape[0]
    tau = jnp.argmin(dist)
    v_c = x[jnp.minimum(tau + 1, t - 1)] - x[jnp.maximum(tau - 1, 0)]
    d_c = closest[tau] - x[tau]
    b, ok = _normalized_cross(d_c, v_c)
    return b, ok & jnp.isfinite(dist[tau])


def algorithm2(
    x: Float[Array, "t 3"], dist: Float[Array, " t"], radius: Float[Array, ""]
) -> tuple[Float[Array, " 3"], Bool[Array, ""]]:
    """Algorithm 2 for one control point and one obstacle, radius ``radius`` [m]."""
    t = x.shape[0]
    within = dist < radius
    tau_min = jnp.argmax(within)
    tau_max = t - 1 - jnp.argmax(within[::-1])
    tau = (tau_min + tau_max) // 2
    b, ok = _normalized_cross(x[tau_min] - x[tau], x[tau_max] - x[tau])
    return b, ok & jnp.any(within) & (tau_max > tau_min)


def obstacle_distances(
    cloud: PointCloud, x: Float[Array, "t 3"], num_obstacles: int
) -> tuple[Float[Array, "t num_obstacles"], Float[Array, "t num_obstacles 3"]]:
    """Distance of each trajectory point to each obstacle's closest cloud point, and that point
    (inf and the trajectory point itself for obstacles without points)."""

    def one(p):
        d = jnp.where(cloud.valid, safe_norm(cloud.points - p), jnp.inf)
        mine = cloud.obstacle_id[None] == jnp.arange(num_obstacles)[:, None]
        masked = jnp.where(mine, d[None], jnp.inf)
        k = jnp.argmin(masked, axis=1)
        dist = masked[jnp.arange(num_obstacles), k]
        return dist, jnp.where(jnp.isfinite(dist)[:, None], cloud.points[k], p)

    return jax.vmap(one)(x)


def extract_field_vectors(
    model: RobotModel,
    cloud: PointCloud,
    path: Float[Array, "t n"],
    num_obstacles: int,
    radius: Float[Array, ""],
) -> Extraction:
    """Algorithms 1 and 2 for every control point and obstacle along a joint path (jittable;
    ``num_obstacles`` static)."""
    kin = jax.vmap(lambda q: forward_kinematics(model, q))(path)
    cp_paths = jnp.concatenate([kin.ee_pos[:, None], kin.cp_pos], axis=1)  # (t, k1, 3)

    def per_cp(x):
        dist, closest = obstacle_distances(cloud, x, num_obstacles)  # (t, obs), (t, obs, 3)
        b1, v1 = jax.vmap(algorithm1, in_axes=(None, 1, 1))(x, dist, closest)
        b2, v2 = jax.vmap(algorithm2, in_axes=(None, 1, None))(x, dist, radius)
        return b1, v1, b2, v2

    b1, v1, b2, v2 = jax.vmap(per_cp, in_axes=1)(cp_paths)
    return Extraction(cp_paths=cp_paths, b1=b1, valid1=v1, b2=b2, valid2=v2)
