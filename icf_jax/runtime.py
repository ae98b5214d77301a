"""Process-wide JAX settings for low per-call latency on CPU (the real-robot control loop).

A control command is a jitted call of about 0.1 ms. At that size, handing work to other
threads costs more than it gains (measured on a 2-core VM): the thread hand-off of async dispatch
15-20 us; multi-threaded Eigen products and concurrently scheduled kernels up to ~100 us of
waiting per call; XLA splitting one kernel's loop over its intra-op worker threads 0.03-0.05 ms
per command (0.075 ms with one worker against 0.10-0.13 ms with two, 1000 cloud points).
:func:`configure_low_latency` turns all three off and widens the vectors:

- ``jax_cpu_enable_async_dispatch = False`` (the call runs on the calling thread);
- the XLA flags ``--xla_cpu_multi_thread_eigen=false
  --xla_cpu_enable_concurrency_optimized_scheduler=false``;
- ``--xla_cpu_prefer_vector_width=512``: LLVM otherwise keeps XLA's kernels to 256-bit vectors
  on AVX-512 CPUs; the per-pair kernels of a command then take 16% less (0.107 -> 0.090 ms per
  command in an interleaved A/B on a 2-core Xeon, 1000 points); a CPU without AVX-512 ignores
  it;
- ``--xla_cpu_enable_fast_math=true`` with NaN, inf, division and library functions honoured
  (the four ``--xla_cpu_fast_math_honor_*`` flags): what remains is reassociation (and fused
  multiply-adds), which lets LLVM vectorise the one-pass sums over the cloud points
  (``_sums.sums_last``). Without it that loop runs scalar. Measured on a 2-core Xeon with the
  one-pass sums, against the previous code: 64 agents on a 5,788-point shelf 1,281 -> 3,921
  agent-steps/s; the 10,000-point command 0.15-0.19 -> 0.09-0.13 ms (docs/benchmarks.md).
  Sums then differ from a sequential sum by rounding only; the test suite runs with these flags
  (tests/conftest.py);
- ``--xla_cpu_experimental_ynn_fusion_type=`` (empty: none): XLA otherwise hands small
  products to YNNPACK, and the command's one product of 7 x 4 x 12 becomes a library call of
  ~5 us where XLA's own loop takes ~1 us (profiled). Measured on a 2-core AMD EPYC, processes
  alternated: the public command at 1,000 points 125-127 -> 115-121 us, 64 agents x 1,000
  points 55-60k -> 54-63k agent-steps/s, the same outputs;
- one intra-op worker: XLA sizes that pool by the CPU affinity of the thread that starts the CPU
  backend, so the backend is started while this thread is pinned to one core, and the affinity
  is restored at once, for this thread and for the threads the backend started meanwhile.
  Computations then run on the calling thread, on whichever core the OS gives it; threads
  started later (the planner's) keep every core. Batched agent rollouts lose nothing
  measurable by the one worker (16 agents x 40 steps x 1000 points: 105 vs 103 ms).
  :func:`with_caller_core` (called by ``Controller.command`` and the simulation loop) keeps
  that worker on the caller's core, for the programs that XLA still hands work to it.

It also keeps compiled programs on disk (:func:`configure_compilation_cache`): a scene's
programs take 20-90 s to compile on a 2-core CPU, and a later ``icf run``, benchmark worker or
soak shard then loads them instead.

Call it before the first JAX computation of the process (the flags and the pool are fixed when
the CPU backend starts; a later call raises); ``icf run``, ``icf viz``, the benchmark workers and
``scripts/bench_control.py`` do.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Callable
from typing import Any

import jax
from jax._src import xla_bridge

LOW_LATENCY_XLA_FLAGS = (
    "--xla_cpu_multi_thread_eigen=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
    "--xla_cpu_prefer_vector_width=512",
    # reassociation only: LLVM may then vectorise sums (NaN, inf, division and library
    # functions keep their IEEE behaviour)
    "--xla_cpu_enable_fast_math=true",
    "--xla_cpu_fast_math_honor_nans=true",
    "--xla_cpu_fast_math_honor_infs=true",
    "--xla_cpu_fast_math_honor_division=true",
    "--xla_cpu_fast_math_honor_functions=true",
    # no YNNPACK fusions: the command's one small product (7 x 4 x 12) otherwise becomes a
    # library call of ~5 us
    "--xla_cpu_experimental_ynn_fusion_type=",
)
_state: dict[str, Any] = {"configured": False}


def set_xla_flags() -> None:
    """Add :data:`LOW_LATENCY_XLA_FLAGS` to ``XLA_FLAGS``, keeping any flag the user set; they
    take effect only if the CPU backend has not started yet."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    names = {f.split("=")[0] for f in flags}
    flags += [f for f in LOW_LATENCY_XLA_FLAGS if f.split("=")[0] not in names]
    os.environ["XLA_FLAGS"] = " ".join(flags)


CACHE_ENV = "ICF_JAX_CACHE"


def configure_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache; returns its folder (None: off).

    The folder is JAX's own setting where the user made one (``JAX_COMPILATION_CACHE_DIR``),
    else ``$ICF_JAX_CACHE``, else ``~/.cache/icf_jax/xla``; ``ICF_JAX_CACHE=off`` turns it off.
    Programs that compile in under a second are not stored; the folder is kept under 4 GiB
    (least recently used programs go first) unless the user set JAX's limit."""
    own = jax.config.jax_compilation_cache_dir  # type: ignore[attr-defined]  # untyped flag
    if own:
        return str(own)
    folder = os.environ.get(CACHE_ENV, "")
    if folder.lower() == "off":
        return None
    folder = folder or os.path.join(os.path.expanduser("~"), ".cache", "icf_jax", "xla")
    jax.config.update("jax_compilation_cache_dir", folder)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    if "JAX_COMPILATION_CACHE_MAX_SIZE" not in os.environ:
        jax.config.update("jax_compilation_cache_max_size", 4 << 30)
    return folder


def configure_low_latency() -> None:
    """Apply the low-latency CPU settings and the compilation cache (idempotent; keeps XLA
    flags and cache settings the user set)."""
    if _state["configured"]:
        return
    if xla_bridge.backends_are_initialized():
        raise RuntimeError(
            "configure_low_latency() must be called before the first JAX computation of the "
            "process: the CPU backend has started, and its threads and flags are fixed"
        )
    set_xla_flags()
    configure_compilation_cache()
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    # Linux: start the backend pinned to one core (one intra-op worker), then unpin this thread
    # and every thread the backend started meanwhile (they inherit the pin: left alone, all of
    # XLA's threads of every icf process on a host shared its first core)
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    before = _threads()
    if cores is not None:
        os.sched_setaffinity(0, {min(cores)})
    try:
        jax.devices("cpu")
    finally:
        if cores is not None:
            os.sched_setaffinity(0, cores)
            for tid in _threads() - before:
                try:
                    os.sched_setaffinity(tid, cores)
                except OSError:  # a thread that ended meanwhile
                    pass
    _state["workers"] = _named(_threads() - before, "XLAEigen")
    _state["configured"] = True


def with_caller_core() -> None:
    """Keep XLA's intra-op worker on the core this thread runs on (:func:`configure_low_latency`
    done; else nothing): the jitted call that follows then hands work to it on the same core.

    XLA's CPU executor runs a program inline only when its kernels form a chain; otherwise it
    gives the kernels that are ready together to its intra-op pool, even a pool of one worker,
    and waits for them. Which programs do is an outcome of XLA's fusion and buffer assignment:
    the command at 1,000 static shelf points did, at 250 it did not. Waking the worker on
    another core and waiting for it cost ~40-50 us per command on a 2-core VM (1,000 points:
    78-97 us per public command before, 41 us with this; docs/benchmarks.md).
    The worker is moved only when the caller has changed cores (one ``sched_getcpu`` per call
    otherwise). It serves the other threads' programs from that core too (e.g. a planner's
    agent batches beside the control loop)."""
    workers = _state.get("workers")
    if not workers or _getcpu is None:
        return
    cpu = _getcpu()
    if cpu == _state.get("worker_cpu") or cpu < 0:
        return
    for tid in workers:
        try:
            os.sched_setaffinity(tid, {cpu})
        except OSError:  # the pool ended (interpreter exit)
            pass
    _state["worker_cpu"] = cpu


def _named(tids: set[int], part: str) -> tuple[int, ...]:
    """The threads among ``tids`` whose name contains ``part`` (Linux; empty elsewhere)."""
    found = []
    for tid in sorted(tids):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                if part in f.read():
                    found.append(tid)
        except OSError:
            pass
    return tuple(found)


def _libc_getcpu() -> Callable[[], int] | None:
    """glibc's ``sched_getcpu`` (the vDSO: no system call), or None where there is none."""
    try:
        libc = ctypes.CDLL(None)
        fn = libc.sched_getcpu
    except (OSError, AttributeError):
        return None
    fn.restype = ctypes.c_int
    fn.argtypes = []
    return fn


_getcpu = _libc_getcpu()


def _threads() -> set[int]:
    """This process's thread ids (Linux; empty elsewhere)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()
