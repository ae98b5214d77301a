"""Khatib's artificial potential field (APF, 1986): repulsion from each obstacle's closest point.

For obstacle j at distance rho_j (closest valid cloud point of that obstacle) within the
influence distance rho_0, the potential 1/2 eta (1/rho - 1/rho_0)^2 gives the force

    f_j = eta (1/rho_j - 1/rho_0) / rho_j^2 * (x - x_j) / rho_j,

summed over obstacles (zero beyond rho_0). It pushes straight away from obstacles, so opposed
to the attraction it creates local minima — the failure mode the circular fields avoid.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..world.cloud import PointCloud
from .circular import MIN_DISTANCE, safe_norm


@partial(jax.jit, static_argnames=("num_obstacles",))
def apf_force(
    cloud: PointCloud,
    x: Float[Array, " 3"],
    num_obstacles: int,
    eta: Float[Array, ""],
    rho_0: Float[Array, ""],
) -> Float[Array, " 3"]:
    """Sum of the repulsive APF forces of all obstacles on the point ``x``."""
    diff = x - cloud.points  # from obstacle point to x
    dist = jnp.where(cloud.valid, safe_norm(diff), jnp.inf)

    def one(j):
        dj = jnp.where(cloud.obstacle_id == j, dist, jnp.inf)
        k = jnp.argmin(dj)
        rho = jnp.clip(dj[k], MIN_DISTANCE, 2.0 * rho_0)  # finite also without points
        active = dj[k] <= rho_0
        mag = eta * (1.0 / rho - 1.0 / rho_0) / rho**2
        direction = diff[k] / rho
        return jnp.where(active, mag, 0.0) * direction

    return jnp.sum(jax.vmap(one)(jnp.arange(num_obstacles)), axis=0)
