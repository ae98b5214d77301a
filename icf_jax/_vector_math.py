"""Elementwise functions in the forms XLA:CPU vectorises.

XLA:CPU emits ``rsqrt`` (and ``1 / sqrt(x)``, which its simplifier rewrites to it) as a
scalar hardware estimate refined per element, with a branch on the input's class: no SIMD
loop. Measured on a 2-core AMD EPYC (AVX-512), 1.3 M float32 values: ``rsqrt`` 3.8 ns per
value, ``sqrt(1 / x)`` 0.19 ns, with a smaller error against the float64 value (largest
relative error 8.8e-8 against 1.6e-7): a division and a square root, each correctly rounded
and vectorised. GPUs keep their one-instruction ``rsqrt``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


def inverse_sqrt(x: Float[Array, "*shape"]) -> Float[Array, "*shape"]:
    """1 / sqrt(x) for x > 0, vectorised on CPU (module docstring)."""
    return jax.lax.platform_dependent(x, cpu=_sqrt_of_reciprocal, default=jax.lax.rsqrt)


def _sqrt_of_reciprocal(x: Array) -> Array:
    return jnp.sqrt(1.0 / x)
