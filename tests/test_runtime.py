"""configure_low_latency: computations run on the calling thread (one intra-op worker, no async
dispatch), the caller's CPU affinity is left as it was, and a late call is an error, not a
silent no-op. Each case runs in a fresh interpreter (the settings are fixed per process)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc")


def _python(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_work_runs_on_the_calling_thread_and_affinity_is_kept():
    """The low-latency settings: computations on the calling thread, and every thread of the
    process back on all the cores it had."""
    result = _python(
        """
        import os
        import icf_jax as ij
        before = os.sched_getaffinity(0)
        ij.configure_low_latency()
        ij.configure_low_latency()  # idempotent
        assert os.sched_getaffinity(0) == before, (os.sched_getaffinity(0), before)
        import jax, jax.numpy as jnp

        def ticks():
            out = {}
            for t in os.listdir("/proc/self/task"):
                stat = open(f"/proc/self/task/{t}/stat").read().rsplit(")", 1)[1].split()
                out[int(t)] = int(stat[11]) + int(stat[12])  # utime + stime
            return out

        f = jax.jit(lambda x: jnp.exp(jnp.sin(x) * 3.0).sum())
        x = jnp.ones((2000, 2000))
        f(x).block_until_ready()  # compile outside the measurement
        start = ticks()
        for _ in range(150):
            f(x).block_until_ready()
        end = ticks()
        used = {t: end[t] - start.get(t, 0) for t in end}
        main = used.pop(os.getpid())
        print(main, sum(used.values()))
        assert main > 0 and sum(used.values()) <= 0.1 * main, (main, used)
        # no thread the backend started keeps the pin it was started under: else every icf
        # process of a many-core host ran XLA's threads on one core
        pinned = {
            t: os.sched_getaffinity(int(t))
            for t in os.listdir("/proc/self/task")
            if os.sched_getaffinity(int(t)) != before
        }
        assert not pinned, pinned
        """
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_worker_follows_the_commanding_thread():
    """XLA's intra-op worker is moved to the core of the thread that calls
    ``Controller.command`` (``runtime.with_caller_core``), and follows it to another core; a
    work hand-off then stays on one core."""
    result = _python(
        """
        import os
        import numpy as np
        import icf_jax as ij
        from icf_jax.control import make_params
        from icf_jax.planners.reactive import Controller
        from icf_jax.runtime import _named, _threads

        ij.configure_low_latency()
        workers = _named(_threads(), "XLAEigen")
        assert workers, "no XLA intra-op worker found"
        model = ij.panda()
        points = np.random.default_rng(0).normal(size=(300, 3)) * 0.1 + [0.5, 0.0, 0.5]
        cloud = ij.cloud_from_points(points, 512, cluster_radius=0.05)
        # one field vector per cluster of the cloud (the controller refuses ids beyond them)
        params = make_params(model, int(np.max(np.asarray(cloud.obstacle_id))) + 1, "cf-fixed")
        ctrl = Controller(model, params, np.array([0.5, 0.0, 0.3]), np.eye(3))
        all_cores = os.sched_getaffinity(0)
        for core in sorted(all_cores)[:2]:
            os.sched_setaffinity(0, {core})  # the caller on this core only
            ctrl.command(np.asarray(ij.PANDA_HOME), np.zeros(7), cloud)
            got = {t: os.sched_getaffinity(t) for t in workers}
            assert all(a == {core} for a in got.values()), (core, got)
        os.sched_setaffinity(0, all_cores)
        print("ok", len(all_cores))
        """
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.startswith("ok")


def test_a_call_after_the_first_computation_raises():
    result = _python(
        """
        import jax.numpy as jnp
        import icf_jax as ij
        jnp.zeros(3).block_until_ready()
        ij.configure_low_latency()
        """
    )
    assert result.returncode != 0
    assert "must be called before the first JAX computation" in result.stderr


def test_compilation_cache_folder_follows_the_settings(tmp_path):
    """configure_low_latency turns on JAX's persistent cache: JAX's own setting where the user
    made one, else $ICF_JAX_CACHE (``off``: none), else ~/.cache/icf_jax/xla."""
    code = """
        import jax, icf_jax as ij
        ij.configure_low_latency()
        print(jax.config.jax_compilation_cache_dir)
        """
    env_cases = [
        ({"ICF_JAX_CACHE": str(tmp_path / "mine")}, str(tmp_path / "mine")),
        ({"ICF_JAX_CACHE": "off"}, "None"),
        (
            {"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax"), "ICF_JAX_CACHE": "x"},
            str(tmp_path / "jax"),
        ),  # fmt: skip
        ({"HOME": str(tmp_path)}, str(tmp_path / ".cache" / "icf_jax" / "xla")),
    ]
    for extra, expected in env_cases:
        env = {k: v for k, v in os.environ.items()
               if k not in ("JAX_COMPILATION_CACHE_DIR", "ICF_JAX_CACHE")}  # fmt: skip
        env.update(extra)
        result = subprocess.run(
            [sys.executable, "-c", textwrap.dedent(code)],
            capture_output=True, text=True, timeout=300, check=False, env=env,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        assert result.stdout.strip().splitlines()[-1] == expected, (extra, result.stdout)


def test_small_products_stay_xla_loops():
    """The flags (set by conftest, as ``icf run`` sets them) keep small batched products out of
    YNNPACK: the command's 7 x 4 x 12 product compiles to XLA's own loop, no library fusion."""
    import jax
    import jax.numpy as jnp

    product = jax.jit(lambda a, b: jnp.einsum("kij,kjl->kil", a, b))
    text = product.lower(jnp.ones((7, 4, 4)), jnp.ones((7, 4, 12))).compile().as_text()
    assert not [line for line in text.splitlines() if "ynn_fusion" in line]
