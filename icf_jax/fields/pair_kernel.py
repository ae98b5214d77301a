"""The rigid force path's pair loop as one Pallas (Triton) kernel, for GPUs.

:func:`~icf_jax.fields.circular.cp_forces_rigid` needs, per (control point, block of one
obstacle's slots), seven sums over the block's points and, for the first control point, the
closest valid slot. XLA's GPU compiler splits that loop in two: one kernel computes the pair
weights and masks and writes them out, (agents, control points, blocks, slots) floats and
booleans per agent step, and a second reduces them (H200, 4,096 agents x 1,000 points: 122 +
112 us, and 18.5 us for the closest-point search, of a 411 us agent step). This kernel keeps
pairs, sums and the closest-slot search in registers: 194 us for all three, 350 us per step,
1.04e7 -> 1.21e7 agent-steps/s (docs/benchmarks.md, "Predictive agents", 2026-12-23, fifth
session); with the logistic weight through the approximate tanh 175 us (seventh session).

Layout: one program per (agent, block), one warp each (Pallas' batching adds the agents to the
grid), the pairs as a (slots, control points) tile summed over its first axis, blocks of 64
slots (``world.cloud.GPU_BLOCK``). The likely reason for the orientation's gain: Triton spreads
a tile's last axis over the warp's lanes, so as (control points, slots) each of the 7 x 8 sums
is a reduction across lanes, and as (slots, control points) more of it stays in a lane's
registers. H200, 4,096 agents x 1,000 points x 200 steps, variants compiled in one process and
called in turn, two rounds (docs/benchmarks.md, 2026-12-24, ninth session): (control points,
slots) with blocks of 128 1.425e7 agent-steps/s, (slots, control points) with blocks of 128
1.655e7, of 64 1.76e7, of 32 1.51e7, of 256 7.0e6. Also measured and dropped: four warps per
program (cross-warp reductions; slower than XLA in a whole benchmark), two warps with the
transposed tile (1.21e7), one program per agent looping over its blocks (468 us: too few warps
to hide latency), several agents per program (1.9-7.5 ms: register spills), the slots as
(4, 32) per control point (9.9e6); 2 or 4 of an agent's blocks in turn per program (no change),
and one program per agent for the whole rigid force path, the per-block terms and their sums
over the blocks in registers (4,096 agents 1.77-1.79e7 -> 1.72-1.75e7, 64 agents -26 %;
eleventh session). The kernel issues ~70 % of the instructions an H200 could (its PTX per thread:
``scripts/gpu_kernels.py``), so its time follows its instructions per pair.

The points enter as their offsets from their block's origin (``PointCloud.block_offset``, the
template's local points: one array for every agent) and each control point as its offset from
that origin, y = x - origin: then d = offset - y, and no posed cloud per agent is written for
the kernel to read. Equal to the XLA loop up to rounding (tests/test_pair_kernel.py, through
Pallas' interpreter on CPU; on an H200 the two gave the same collision outcome for every one of
4,096 agents over 200 steps).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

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


PairTerms = Callable[..., tuple[Array, ...]]


def block_sums(
    terms: PairTerms,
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
    """Per (control point, block): the sums over the block's slots of the seven ``terms``
    (``fields.circular.rigid_pair_terms``: n w_cf, d w_d, the mask) at d_i = offset_i - y; per
    block: the first control point's least squared distance to a valid slot (inf if none) and
    the first slot at it. ``interpret`` runs the kernel through Pallas' interpreter (any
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

    # the logistic weight as 1/2 (1 + tanh) with the hardware's approximate tanh (one
    # instruction; float32 only) where compiled; the interpreter has no inline assembly
    if not interpret and y.dtype == jnp.float32:
        terms = functools.partial(terms, amplitude=_approx_logistic)
    sums, least, first = pl.pallas_call(
        functools.partial(_kernel, terms),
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


def _approx_logistic(s: Array, alpha: Array, beta: Array) -> Array:
    """f(s) = 1/2 (1 + tanh(alpha - beta s)), the paper's form, through PTX's ``tanh.approx``
    (absolute error of f below 3e-4): the exact ``exp`` and division in IEEE precision were
    the kernel's largest cost (H200: the kernel 199 -> 175 us per step; drift and collision
    outcomes in docs/benchmarks.md, 2026-12-24, seventh session)."""
    from jax.experimental.pallas import triton as pl_triton

    return 0.5 + 0.5 * pl_triton.approx_tanh(alpha - beta * s)


def _kernel(terms, p_ref, n_ref, v_ref, y_ref, s_ref, sums_ref, least_ref, first_ref) -> None:
    """One agent's block: (slots, kp) pairs, reduced over the slots (axis 0: see the module's
    "Layout")."""
    k_cf, d_range, alpha, beta = (s_ref[i] for i in range(4))
    n = tuple(n_ref[c, :][:, None] for c in range(3))  # (slots, 1)
    valid = v_ref[:][:, None] > 0.5
    d = tuple(p_ref[c, :][:, None] - y_ref[c, :][None, :] for c in range(3))  # (slots, kp)
    for i, term in enumerate(terms(n, d, valid, k_cf, d_range, alpha, beta)):
        sums_ref[i, :] = jnp.sum(term, axis=0)
    sums_ref[SUMS, :] = jnp.zeros_like(sums_ref[0, :])  # padding row: Triton tiles are 2^n
    # the closest valid slot to the first control point only (the others' are not needed)
    d0 = tuple(p_ref[c, :] - y_ref[c, 0] for c in range(3))  # (slots,)
    masked = jnp.where(v_ref[:] > 0.5, d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2], jnp.inf)
    least = jnp.min(masked)
    slot = jax.lax.broadcasted_iota(jnp.int32, masked.shape, 0)
    first = jnp.min(jnp.where(masked == least, slot, masked.shape[0]))
    least_ref[:] = jnp.full(least_ref.shape, least)
    first_ref[:] = jnp.full(first_ref.shape, first)
