"""Rotation helpers: the orientation error used by IK and the VLC's rotational part."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._sums import sum_last, total


def rotation_error(rot_goal: Float[Array, "3 3"], rot: Float[Array, "3 3"]) -> Float[Array, " 3"]:
    """Axis-angle vector (world frame, rad) of ``rot_goal @ rot.T``: rotating ``rot`` by it
    gives ``rot_goal``. Finite, with finite gradients, also at 0 and at pi."""
    # Elementwise throughout (no dot, reduce or argmax kernels): this runs in every command.
    r = total(rot_goal[:, i : i + 1] * rot[None, :, i] for i in range(3))
    v = 0.5 * jnp.stack([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = jnp.sqrt(sum_last(v * v) + 1e-30)  # sin(theta)
    c = jnp.clip(0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0), -1.0, 1.0)  # cos(theta)
    theta = jnp.arctan2(s, c)
    general = v * (theta / s)
    # Near pi the antisymmetric part vanishes; take the axis from the symmetric part instead:
    # (R + R^T) / 2 = c I + (1 - c) a a^T, so b = a a^T exactly, and a is its column with the
    # largest diagonal entry (the first one on ties) over that entry's root (1 - c >= 1 here).
    sym = 0.5 * (r + r.T)
    b = (sym - c * jnp.eye(3, dtype=r.dtype)) / jnp.maximum(1.0 - c, 1e-6)
    first = (b[0, 0] >= b[1, 1]) & (b[0, 0] >= b[2, 2])
    second = ~first & (b[1, 1] >= b[2, 2])
    column = jnp.where(first, b[:, 0], jnp.where(second, b[:, 1], b[:, 2]))
    diagonal = jnp.where(first, b[0, 0], jnp.where(second, b[1, 1], b[2, 2]))
    axis = column / jnp.sqrt(jnp.maximum(diagonal, 1e-30))
    axis = axis * jnp.where(sum_last(axis * v) < 0, -1.0, 1.0)
    return jnp.where((c < -0.999) & (s < 0.05), theta * axis, general)
