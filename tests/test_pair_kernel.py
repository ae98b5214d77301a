"""The GPU pair kernel of the rigid force path (``fields.pair_kernel``), run through Pallas'
interpreter on CPU: against a NumPy transcription in float64, and against the XLA loop it
replaces on GPU (values, the closest point, derivatives)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

from icf_jax.fields import pair_kernel
from icf_jax.fields.circular import _rigid_sums, _rigid_sums_kernel, rigid_pair_weights
from icf_jax.world.cloud import cloud_at, cloud_template
from icf_jax.world.obstacles import Motion, Obstacle
from icf_jax.world.primitives import stack_obstacles

K_CF, D_RANGE, ALPHA, BETA = 0.4, 0.25, 5.0, 50.0


def np_block_sums(offset, normal, valid, y):
    """The seven sums per (control point, block) and control point 0's closest slot per block,
    transcribed from cp_forces_rigid's docstring (d = offset - y)."""
    d = offset[None] - y[:, :, None, :]  # (k, blocks, slots, 3)
    dist = np.linalg.norm(d, axis=-1)
    used = valid[None] & (np.sum(normal[None] * d, axis=-1) < 0.0) & (dist <= D_RANGE)
    w_cf = used * K_CF * np.minimum(1.0 / dist, 1e3)
    w_d = used * 0.5 * (1.0 + np.tanh(ALPHA - BETA * dist)) / dist
    sums = np.concatenate(
        [
            np.sum(normal[None] * w_cf[..., None], axis=2),
            np.sum(d * w_d[..., None], axis=2),
            np.sum(used, axis=2)[..., None],
        ],
        axis=-1,
    )
    sq0 = np.where(valid, np.sum(d[0] ** 2, axis=-1), np.inf)
    return np.moveaxis(sums, -1, 0), sq0.min(axis=1), sq0.argmin(axis=1)


@pytest.mark.parametrize("k", [8, 5])
def test_block_sums_match_numpy(k):
    """Random blocks (one of them empty) and control points, 5 of them padded to 8 inside: every
    sum, the least distance and the first slot at it, in float32 against float64."""
    rng = np.random.default_rng(k)
    nb, m = 5, 32
    offset = rng.normal(scale=0.1, size=(nb, m, 3))
    normal = rng.normal(size=(nb, m, 3))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    valid = rng.random((nb, m)) < 0.8
    valid[3] = False  # a block of padding: no point, an infinite least distance
    y = rng.normal(scale=0.12, size=(k, nb, 3))
    f32 = [jnp.asarray(a, jnp.float32) for a in (offset, normal)]
    scalars = [jnp.float32(s) for s in (K_CF, D_RANGE, ALPHA, BETA)]
    sums, least, first = pair_kernel.block_sums(
        rigid_pair_weights,
        *f32,
        jnp.asarray(valid),
        jnp.asarray(y, jnp.float32),
        *scalars,
        interpret=True,
    )
    want, want_least, want_first = np_block_sums(offset, normal, valid, y)
    assert sums.shape == (7, k, nb)
    assert np.sum(want[6]) > 20  # enough pairs in range to mean something
    assert_close(sums, want, 1e-4 * np.abs(want).max())
    assert np.array_equal(np.asarray(sums[6]), want[6])  # counts exactly
    assert np.isinf(least[3]) and np.isinf(want_least[3])
    ok = np.isfinite(want_least)
    assert_close(np.asarray(least)[ok], want_least[ok], 1e-6)
    assert np.array_equal(np.asarray(first)[ok], want_first[ok])


def posed_cloud(seed: int, dtype):
    rng = np.random.default_rng(seed)
    obs = [
        Obstacle("box", (0.06, 0.1, 0.05), (0.1, 0.0, 0.05), (0.9, 0.1, 0.3, 0.3),
                 motion=Motion.constant(tuple(rng.normal(scale=0.3, size=3)))),
        Obstacle("sphere", (0.07,), (-0.1, 0.1, 0.0),
                 motion=Motion.constant(tuple(rng.normal(scale=0.3, size=3)))),
    ]  # fmt: skip
    tpl = cloud_template(obs, 0.03, 512, dtype=dtype, block=32)
    return cloud_at(tpl, stack_obstacles(obs, capacity=3, dtype=dtype), 0.3), rng


@pytest.mark.slow  # two interpreted kernels and two XLA loops to compile, with derivatives
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_kernel_path_matches_the_xla_loop(dtype):
    """A posed template: the kernel path's sums, closest distance and closest index equal the
    XLA loop's; its derivative (the XLA loop's, by construction) is wired to the same inputs."""
    cloud, rng = posed_cloud(7, dtype)
    assert cloud.block_offset is not None and cloud.block & (cloud.block - 1) == 0
    x = jnp.asarray(rng.uniform(-0.1, 0.1, size=(6, 3)), dtype)
    scalars = tuple(jnp.asarray(s, dtype) for s in (K_CF, D_RANGE, ALPHA, BETA))
    (sums, (dist, index)) = _rigid_sums_kernel(cloud, x, *scalars)
    (want, (want_dist, want_index)) = _rigid_sums(cloud, x, *scalars)
    assert float(np.sum(want[6])) > 20
    tol = 1e-4 if dtype == jnp.float32 else 1e-9
    # compiled on a GPU, float32 kernels take the logistic weight through the approximate tanh
    # (error below 3e-4 per pair, pair_kernel._approx_logistic)
    rel = 2e-3 if dtype == jnp.float32 and jax.default_backend() == "gpu" else tol
    for got, ref in zip(sums, want, strict=True):
        assert_close(got, ref, rel * float(np.max(np.abs(np.stack(want)))))
    assert_close(dist, want_dist, tol)
    assert int(index) == int(want_index)
    tangent = jnp.asarray(rng.normal(size=x.shape), dtype)

    def rep(fn):
        return lambda xx: fn(cloud, xx, *scalars)[0][3]  # sum d w_d, x component

    _, d_kernel = jax.jvp(rep(_rigid_sums_kernel), (x,), (tangent,))
    _, d_xla = jax.jvp(rep(_rigid_sums), (x,), (tangent,))
    assert float(jnp.max(jnp.abs(d_xla))) > 0
    assert_close(d_kernel, d_xla, 1e-12)
