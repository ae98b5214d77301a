"""The rigid force path's pair loop as one Pallas (Triton) kernel, for GPUs.

:func:`~icf_jax.fields.circular.cp_forces_rigid` needs, per (control point, block of one
obstacle's slots), seven sums over the block's points and, for the first control point, the
closest valid slot. XLA's GPU compiler splits that loop in two: one kernel computes the pair
weights and masks and writes them out, (agents, control points, blocks, slots) floats and
booleans per agent step, and a second reduces them (H200, 4,096 agents x 1,000 points: 122 +
112 us, and 18.5 us for the closest-point search, of a 411 us agent step). This kernel keeps
pairs, sums and the closest-slot search in registers: 194 us for all three, 350 us per step,
1.04e7 -> 1.21e7 agent-steps/s (docs/benchmarks.md, "Predictive agents", 2026-12-23, fifth
session).

Layout: one program per (agent, block), one warp each (Pallas' batching adds the agents to the
grid). Measured and dropped: four warps per program (cross-warp reductions; slower than XLA in
a whole benchmark), one program per agent looping over its blocks (468 us: too few warps to
hide latency), several agents per program (1.9-7.5 ms: register spills).

The points enter as their offsets from their block's origin (``PointCloud.block_offset``, the
template's local points: one array for every agent) and each control point as its offset from
that origin, y = x - origin: then d = offset - y, and no posed cloud per agent is written for
the kernel to read. Equal to the XLA loop up to rounding (tests/test_pair_kernel.py, through
Pallas' interpreter on CPU; on an H200 the two gave the same collision outcome for every one of
4,096 agents over 200 steps).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

EPS = 1e-9  # as fields.circular.EPS
MIN_DISTANCE = 1e-3  # as fields.circular.MIN_DISTANCE
SUMS = 7  # sum n w_cf (3), sum d w_d (3), count
NUM_WARPS = 1  # per program: one agent's block (docstring)


def supported(block: int) -> bool:
    """Whether the kernel can serve blocks of ``block`` slots here: a CUDA device is present,
    this JAX has Pallas' Triton backend, and the block fits a Triton tile (a power of two)."""
    return block >= 16 and block & (block - 1) == 0 and _available()


@functools.cache
def _available() -> bool:
    try:
        if not jax.devices("cuda"):
            return False
        from jax.experimental.pallas import triton  # noqa: F401
    except (RuntimeError, ImportError):  # no CUDA backend; a JAX without the Triton backend
        return False
    return True


def _pow2(n: int) -> int:
    return 1 << max(n - 1, 0).bit_length()


def block_sums(
    offset: Float[Array, "blocks slots 3"],
    normal: Float[Array, "blocks slots 3"],
    valid: Bool[Array, "blocks slots"],
    y: Float[Array, "k blocks 3"],
    k_cf: Array,
    d_range: Array,
    alpha: Array,
    beta: Array,
    interpret: bool = False,
) -> tuple[Float[Array, "7 k blocks"], Float[Array, " blocks"], Int[Array, " blocks"]]:
    """Per (control point, block): sum_i n_i w_cf,i, sum_i d_i w_d,i and the count of used
    points (``fields.circular.cp_forces_rigid``'s seven sums, d_i = offset_i - y); per block:
    the first control point's least squared distance to a valid slot (inf if none) and the
    first slot at it. ``interpret`` runs the kernel through Pallas' interpreter (any
    backend)."""
    nb, m, _ = offset.shape
    k = y.shape[0]
    kp = _pow2(k)  # control points padded to a power of two, far away (no point in range)
    far = jnp.full((kp - k, nb, 3), 1e6, y.dtype)
    ys = jnp.transpose(jnp.concatenate([y, far]), (2, 1, 0))  # (3, blocks, kp)
    p = jnp.moveaxis(offset, -1, 0)  # (3, blocks, slots)
    n = jnp.moveaxis(normal, -1, 0)
    scalars = jnp.stack([k_cf, d_range, alpha, beta]).astype(y.dtype)
    from jax.experimental import pallas as pl  # here: an import of ~0.1 s, for GPUs only
    from jax.experimental.pallas import triton as pl_triton

    sums, least, first = pl.pallas_call(
        _kernel,
        out_shape=(
            jax.ShapeDtypeStruct((SUMS + 1, nb, kp), y.dtype),
            jax.ShapeDtypeStruct((nb, kp), y.dtype),
            jax.ShapeDtypeStruct((nb, kp), jnp.int32),
        ),
        grid=(nb,),
        in_specs=[
            pl.BlockSpec((3, None, m), lambda b: (0, b, 0)),
            pl.BlockSpec((3, None, m), lambda b: (0, b, 0)),
            pl.BlockSpec((None, m), lambda b: (b, 0)),
            pl.BlockSpec((3, None, kp), lambda b: (0, b, 0)),
            pl.BlockSpec((4,), lambda b: (0,)),
        ],
        out_specs=(
            pl.BlockSpec((SUMS + 1, None, kp), lambda b: (0, b, 0)),
            pl.BlockSpec((None, kp), lambda b: (b, 0)),
            pl.BlockSpec((None, kp), lambda b: (b, 0)),
        ),
        interpret=interpret,
        compiler_params=pl_triton.CompilerParams(num_warps=NUM_WARPS, num_stages=1),
        name="rigid_block_sums",
    )(p, n, valid.astype(y.dtype), ys, scalars)
    return jnp.swapaxes(sums[:SUMS, :, :k], 1, 2), least[:, 0], first[:, 0]


def _kernel(p_ref, n_ref, v_ref, y_ref, s_ref, sums_ref, least_ref, first_ref) -> None:
    """One agent's block: (kp, slots) pairs, reduced over the slots (the XLA loop's arithmetic,
    ``fields.circular._rigid_sums``)."""
    k_cf, d_range, alpha, beta = (s_ref[i] for i in range(4))
    p = [p_ref[c, :][None, :] for c in range(3)]  # (1, slots)
    n = [n_ref[c, :][None, :] for c in range(3)]
    valid = v_ref[:][None, :] > 0.5
    d = [p[c] - y_ref[c, :][:, None] for c in range(3)]  # (kp, slots)
    sq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    inv = jnp.where(sq > EPS * EPS, jax.lax.rsqrt(jnp.maximum(sq, EPS * EPS)), 0.0)
    dist = sq * inv
    facing = n[0] * d[0] + n[1] * d[1] + n[2] * d[2] < 0.0
    used = valid & facing & (dist <= d_range)
    w_cf = jnp.where(used, k_cf * jnp.minimum(inv, 1.0 / MIN_DISTANCE), 0.0)
    amp = 1.0 / (1.0 + jnp.exp(jnp.minimum(-2.0 * (alpha - beta * dist), 80.0)))
    w_d = jnp.where(used, amp * inv, 0.0)
    for c in range(3):
        sums_ref[c, :] = jnp.sum(n[c] * w_cf, axis=1)
        sums_ref[3 + c, :] = jnp.sum(d[c] * w_d, axis=1)
    sums_ref[6, :] = jnp.sum(used.astype(sq.dtype), axis=1)
    sums_ref[7, :] = jnp.zeros_like(sums_ref[6, :])  # padding row: Triton tiles are powers of 2
    masked = jnp.where(valid, sq, jnp.inf)
    least = jnp.min(masked, axis=1)
    slot = jax.lax.broadcasted_iota(jnp.int32, masked.shape, 1)
    least_ref[:] = least
    first_ref[:] = jnp.min(jnp.where(masked == least[:, None], slot, masked.shape[1]), axis=1)
