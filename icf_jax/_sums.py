"""Sums as explicit elementwise adds, for the latency-bound control command.

On CPU a ``reduce`` is an XLA kernel of its own, and the runtime allocates buffers for its
reducer's scalars on every call; a chain of adds over a short static axis is elementwise, so XLA
fuses it into the neighbouring kernel (docs/benchmarks.md, "One control command").
"""

from __future__ import annotations

import operator
from collections.abc import Iterable
from functools import reduce

import jax.numpy as jnp
from jaxtyping import Array, Float


def total(terms: Iterable[Array]) -> Array:
    """Sum of arrays as explicit elementwise adds."""
    return reduce(operator.add, terms)


def sum_last(a: Float[Array, "... m"]) -> Float[Array, " ..."]:
    """Sum over a short last axis as explicit adds (a ``jnp.sum`` beyond 8 entries)."""
    if a.shape[-1] > 8:
        return jnp.sum(a, axis=-1)
    return total(a[..., i] for i in range(a.shape[-1]))
