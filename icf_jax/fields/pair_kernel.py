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
grid), blocks of 64 slots (``world.cloud.GPU_BLOCK``). The program walks its block's slots in
groups of 32 / kp (4 slots for 8 control points): each group is a (slots, control points) tile
with one pair per lane, whose seven terms each lane adds to its running sums with fused
multiply-adds; the sums are reduced across the lanes once, at the end. Written as one
(slots, control points) tile reduced over its slots instead (the tenth session's kernel),
Triton staged every slot's values through shared memory (112 loads per thread), rounded each
product apart from the sum it enters, and held 156 registers per thread: 1,112 machine
instructions per thread against 792 now, and 64 registers (``scripts/gpu_kernels.py``, which
counts them without a GPU). H100, 4,096 agents x 1,000 points (``scripts/bench_agents.py``,
the two codes alternately in one device run, twelfth session): 1.660e7 / 1.659e7 -> 1.910e7 /
1.909e7 agent-steps/s, the kernel 68.5 us per step (it was 103 us on an H200); the same
collision outcome for all 4,096 agents after 200 steps (docs/benchmarks.md).

In compiled float32 kernels the sums' and dot products' multiply-adds go through :func:`_fma`
(PTX ``fma.rn``; the interpreter and float64 take a b + c), since XLA's Triton pipeline emits
every product and sum rounded on its own (``mul.rn``, ``add.rn``), which ``ptxas`` may not
contract. Invalid slots are masked by zeroing their normals (n . d = 0 fails
the facing test), and k_cf scales the sums, not each pair's weight.

Earlier layouts, H200, 4,096 agents x 1,000 points x 200 steps (docs/benchmarks.md, ninth to
eleventh sessions): the pairs as one (control points, slots) tile with blocks of 128 1.425e7
agent-steps/s, as one (slots, control points) tile with blocks of 128 1.655e7, of 64 1.76e7,
of 32 1.51e7, of 256 7.0e6. Also measured and dropped: four warps per program (cross-warp
reductions), two warps with the transposed tile (1.21e7), one program per agent looping over
its blocks (468 us: too few warps to hide latency), several agents per program (1.9-7.5 ms:
register spills), the slots as (4, 32) per control point (9.9e6); 2 or 4 of an agent's blocks
in turn per program (no change), and one program per agent for the whole rigid force path
(4,096 agents 1.77-1.79e7 -> 1.72-1.75e7, 64 agents -26 %; again with this kernel's 64
registers, H100, thirteenth session: 64 agents -32 %, and its 4,096-agent runs did not finish
in 70 s).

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


PairWeights = Callable[..., tuple[Array, Array, Array]]


def block_sums(
    weights: PairWeights,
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
    """Per (control point, block): the seven sums over the block's slots of n w_cf, d w_d and
    the mask, with the ``weights`` of ``fields.circular.rigid_pair_weights``, at d_i =
    offset_i - y; per block: the first control point's least squared distance to a valid slot
    (inf if none) and the first slot at it. ``interpret`` runs the kernel through Pallas'
    interpreter (any backend)."""
    nb, m, _ = offset.shape
    k = y.shape[0]
    kp = _pow2(k)  # control points padded to a power of two, far away (no point in range)
    far = jnp.full((kp - k, nb, 3), 1e6, y.dtype)
    ys = jnp.transpose(jnp.concatenate([y, far]), (2, 1, 0))  # (3, blocks, kp)
    p = jnp.moveaxis(offset, -1, 0)  # (3, blocks, slots)
    # zero normals at invalid slots: n . d = 0 fails the facing test, so the pairs need no mask
    n = jnp.moveaxis(jnp.where(valid[..., None], normal, 0.0), -1, 0)
    scalars = jnp.stack([k_cf, d_range, alpha, beta]).astype(y.dtype)
    from jax.experimental import pallas as pl  # here: an import of ~0.1 s, for GPUs only
    from jax.experimental.pallas import triton as pl_triton

    # the logistic weight as 1/2 (1 + tanh) with the hardware's approximate tanh (one
    # instruction; float32 only) where compiled; the interpreter has no inline assembly
    mul_add = _plain_mul_add
    if not interpret and y.dtype == jnp.float32:
        weights = functools.partial(weights, amplitude=_approx_logistic, mul_add=_fma)
        mul_add = _fma
    sums, least, first = pl.pallas_call(
        functools.partial(_kernel, weights, mul_add),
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

    return _fma(0.5, pl_triton.approx_tanh(_fma(-beta, s, alpha)), 0.5)


def _plain_mul_add(a: Array, b: Array, c: Array) -> Array:
    return c + a * b


def _fma(a: Array | float, b: Array | float, c: Array | float) -> Array:
    """a b + c as one fused multiply-add (PTX ``fma.rn.f32``; float32 only). The Triton
    pipeline of XLA emits every product and sum rounded on its own (``mul.rn``, ``add.rn``),
    which the PTX assembler may not contract: two instructions where one does."""
    from jax.experimental.pallas import triton as pl_triton

    shape = jnp.broadcast_shapes(*(jnp.shape(v) for v in (a, b, c)))
    args = [jnp.broadcast_to(jnp.asarray(v, jnp.float32), shape) for v in (a, b, c)]
    [out] = pl_triton.elementwise_inline_asm(
        "fma.rn.f32 $0, $1, $2, $3;",
        args=args,
        constraints="=f,f,f,f",
        pack=1,
        result_shape_dtypes=[jax.ShapeDtypeStruct(shape, jnp.float32)],
    )
    return out


def _kernel(
    weights, mul_add, p_ref, n_ref, v_ref, y_ref, s_ref, sums_ref, least_ref, first_ref
) -> None:
    """One agent's block: the slots taken in groups, each group's (slots, kp) pairs one per
    lane, the seven sums accumulated per lane and reduced across the lanes at the end (see the
    module's "Layout")."""
    k_cf, d_range, alpha, beta = (s_ref[i] for i in range(4))
    m, kp = p_ref.shape[-1], y_ref.shape[-1]
    group = min(m, max(1, 32 * NUM_WARPS // kp))  # slots per group: one pair per lane
    y = tuple(y_ref[c, :][None, :] for c in range(3))  # (1, kp)
    acc: list[Array] = []
    for start in range(0, m, group):  # unrolled: m / group groups
        rows = slice(start, start + group)
        n = tuple(n_ref[c, rows][:, None] for c in range(3))  # (group, 1)
        d = tuple(p_ref[c, rows][:, None] - y[c] for c in range(3))  # (group, kp)
        # normals are zero at invalid slots (n . d = 0 fails the facing test); k_cf, one per
        # agent, scales the sums of n w_cf below instead of every pair's weight
        w_cf, w_d, used = weights(n, d, True, 1.0, d_range, alpha, beta)
        products = (n[0], n[1], n[2], d[0], d[1], d[2])
        pair_weights = (w_cf,) * 3 + (w_d,) * 3
        if not acc:
            acc = [a * w for a, w in zip(products, pair_weights, strict=True)] + [used]
        else:
            acc = [
                mul_add(a, w, s) for a, w, s in zip(products, pair_weights, acc[:6], strict=True)
            ] + [acc[6] + used]
    for i, total in enumerate(acc):
        sums_ref[i, :] = jnp.sum(total, axis=0) * (k_cf if i < 3 else 1.0)
    sums_ref[SUMS, :] = jnp.zeros_like(sums_ref[0, :])  # padding row: Triton tiles are 2^n
    # the closest valid slot to the first control point only (the others' are not needed)
    d0 = tuple(p_ref[c, :] - y_ref[c, 0] for c in range(3))  # (slots,)
    masked = jnp.where(v_ref[:] > 0.5, d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2], jnp.inf)
    least = jnp.min(masked)
    slot = jax.lax.broadcasted_iota(jnp.int32, masked.shape, 0)
    first = jnp.min(jnp.where(masked == least, slot, masked.shape[0]))
    least_ref[:] = jnp.full(least_ref.shape, least)
    first_ref[:] = jnp.full(first_ref.shape, first)
