"""Sums as explicit elementwise adds, for the latency-bound control command.

On CPU a ``reduce`` is an XLA kernel of its own, and the runtime allocates buffers for its
reducer's scalars on every call; a chain of adds over a short static axis is elementwise, so XLA
fuses it into the neighbouring kernel (docs/benchmarks.md, "One control command").
"""

from __future__ import annotations

import operator
from collections.abc import Iterable
from functools import reduce

import jax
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


@jax.custom_jvp
def _one_pass(arrays: tuple[Array, ...]) -> tuple[Array, ...]:
    zeros = tuple(jnp.zeros((), a.dtype) for a in arrays)
    axis = (arrays[0].ndim - 1,)
    return tuple(
        jax.lax.reduce(
            arrays, zeros, lambda a, b: tuple(x + y for x, y in zip(a, b, strict=True)), axis
        )
    )


@_one_pass.defjvp
def _one_pass_jvp(primals, tangents):  # a sum is linear: the tangents' sums (transposable)
    (arrays,), (dots,) = primals, tangents
    return _one_pass(arrays), tuple(jnp.sum(t, axis=-1) for t in dots)


def sums_last(terms: Iterable[Array]) -> tuple[Array, ...]:
    """Sums over the last axis of several equal-shape arrays in one pass (one variadic
    ``reduce`` per dtype: XLA allows no mixed precision in one): XLA fuses the arrays' common
    producers into the reduction's loop and computes each element once, where one ``jnp.sum``
    per array materialises the shared intermediates and reads them back per sum. LLVM
    vectorises that loop only when it may reassociate the sums (``runtime.set_xla_flags``;
    measured in docs/benchmarks.md)."""
    arrays = tuple(terms)
    groups: dict[jnp.dtype, list[int]] = {}
    for i, a in enumerate(arrays):
        groups.setdefault(a.dtype, []).append(i)
    out: list[Array | None] = [None] * len(arrays)
    for members in groups.values():
        for i, total_i in zip(members, _one_pass(tuple(arrays[i] for i in members)), strict=True):
            out[i] = total_i
    return tuple(a for a in out if a is not None)


def matvec(a: Float[Array, "... m n"], x: Float[Array, " n"]) -> Float[Array, "... m"]:
    """``a @ x`` over a short contracted axis as explicit multiply-adds: elementwise, so XLA
    fuses it with its neighbours, where a matrix-vector ``dot`` of a few joints is a kernel of
    its own (per agent batch, a batched dot)."""
    return total(a[..., i] * x[..., i, None] for i in range(a.shape[-1]))


def vecmat(x: Float[Array, "... m"], a: Float[Array, "... m n"]) -> Float[Array, " n"]:
    """``x @ a`` (a transposed matrix times a vector, e.g. J^T f) as explicit multiply-adds
    over all of ``x``'s axes (``a`` carries them first, then the output axis)."""
    rows = a.reshape(-1, a.shape[-1])
    weights = x.reshape(-1)
    return total(rows[i] * weights[i] for i in range(rows.shape[0]))


def gram(a: Float[Array, "m n"]) -> Float[Array, "m m"]:
    """``a @ a.T`` as explicit multiply-adds over the short axis ``n``."""
    return total(a[:, None, i] * a[None, :, i] for i in range(a.shape[-1]))
