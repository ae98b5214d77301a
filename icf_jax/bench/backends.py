"""Where a suite's runs execute: a local process pool (the default) or Ray tasks on a cluster.

A :class:`Backend` is data (kind, concurrent runs, cluster address); :func:`executor` turns it
into an :class:`Executor` that the suites drive the same way whichever runs them: ``submit`` a
job, ``next_record`` blocks until some job has finished and returns its record. The driver
process alone writes the run log, so resuming works the same on both.

- ``local``: ``workers`` spawned processes (each its own JAX runtime, ending with their parent);
  ``workers == 1`` runs in this process.
- ``ray``: each run one Ray task of one CPU, at most ``workers`` in flight (default: the
  cluster's CPUs), retried up to :data:`RAY_RETRIES` times when its worker process dies (a killed
  or lost node: Ray resubmits it; an exception raised by the run itself is not retried and ends
  the suite). Without ``address`` a local Ray of ``workers`` CPUs is started for the suite and
  shut down after it; ``address="auto"`` joins the cluster this machine belongs to. Needs the
  ``cluster`` extra (``pip install 'icf_jax[cluster]'``).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

Job = tuple[str, str, int]  # method, problem name, seed
Execute = Callable[[str, str, int], dict[str, Any]]
BACKENDS = ("local", "ray")
RAY_RETRIES = 3


@dataclasses.dataclass(frozen=True)
class Backend:
    """How to run a suite: ``kind`` local or ray, ``workers`` runs at a time (ray: None = the
    cluster's CPUs), ``address`` of a Ray cluster (None: start a local one)."""

    kind: str = "local"
    workers: int | None = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in BACKENDS:
            raise ValueError(f"unknown backend {self.kind!r}; expected one of {BACKENDS}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"--jobs must be >= 1, got {self.workers}")
        if self.kind == "local" and self.workers is None:
            raise ValueError("the local backend needs a number of workers (--jobs)")
        if self.address is not None and self.kind != "ray":
            raise ValueError("--address needs --backend ray")

    def describe(self) -> str:
        """The command-line options that select this backend (for reports)."""
        if self.kind == "local":
            return f"--jobs {self.workers}"
        parts = ["--backend ray"]
        if self.address:
            parts.append(f"--address {self.address}")
        if self.workers:
            parts.append(f"--jobs {self.workers}")
        return " ".join(parts)


LOCAL = Backend()  # one process: this one


class Executor:
    """Runs jobs of one suite; see the module docstring."""

    capacity: int  # jobs worth keeping in flight

    def submit(self, job: Job) -> None:
        raise NotImplementedError

    def next_record(self) -> dict[str, Any]:
        """Block until a submitted job has finished; its record."""
        raise NotImplementedError

    @property
    def running(self) -> int:
        raise NotImplementedError


@contextmanager
def executor(backend: Backend, execute: Execute) -> Iterator[Executor]:
    """The executor of ``backend`` for ``execute(method, problem, seed)`` (a picklable
    module-level function or a partial of one), shut down on exit."""
    if backend.kind == "ray":
        with _ray_executor(backend, execute) as ex:
            yield ex
    elif backend.workers == 1:
        yield _InProcess(execute)
    else:
        with _PoolExecutor(backend.workers or 1, execute) as ex:
            yield ex


class _InProcess(Executor):
    def __init__(self, execute: Execute):
        self.execute, self.capacity = execute, 1
        self.queue: list[Job] = []

    def submit(self, job: Job) -> None:
        self.queue.append(job)

    def next_record(self) -> dict[str, Any]:
        return self.execute(*self.queue.pop(0))

    @property
    def running(self) -> int:
        return len(self.queue)


class _PoolExecutor(Executor):
    def __init__(self, workers: int, execute: Execute):
        ctx = multiprocessing.get_context("spawn")
        self.pool = ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),)
        )
        self.execute, self.capacity = execute, workers
        self.futures: set[Future[dict[str, Any]]] = set()
        self.done: list[Future[dict[str, Any]]] = []

    def __enter__(self) -> _PoolExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def submit(self, job: Job) -> None:
        self.futures.add(self.pool.submit(self.execute, *job))

    def next_record(self) -> dict[str, Any]:
        if not self.done:
            finished, self.futures = wait(self.futures, return_when=FIRST_COMPLETED)
            self.done = list(finished)
        return self.done.pop(0).result()

    @property
    def running(self) -> int:
        return len(self.futures) + len(self.done)


def _worker_init(parent: int) -> None:
    # the watchdog first: a parent killed during the imports below is noticed too
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    from ..runtime import configure_low_latency

    configure_low_latency()


def _exit_with_parent(parent: int, period: float = 0.5) -> None:
    """End this worker once its parent is gone (a killed ``icf bench``): without it, a worker
    ran its job to the end and took the next, for minutes, at full CPU (seen on this VM)."""
    while True:
        time.sleep(period)
        if os.getppid() != parent:  # reparented: the parent is gone
            os._exit(1)


def _ray_task(execute: Execute, job: Job) -> dict[str, Any]:
    """One run in a Ray worker process (its first run sets the low-latency JAX options)."""
    from ..runtime import configure_low_latency

    try:
        configure_low_latency()
    except RuntimeError:  # the worker computed with JAX before (an earlier task): set already
        pass
    return execute(*job)


class _RayExecutor(Executor):
    def __init__(self, ray: Any, execute: Execute, capacity: int):
        self.ray, self.capacity = ray, capacity
        self.remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_ray_task)
        self.execute_ref = ray.put(execute)
        self.refs: list[Any] = []

    def submit(self, job: Job) -> None:
        self.refs.append(self.remote.remote(self.execute_ref, job))

    def next_record(self) -> dict[str, Any]:
        ready, self.refs = self.ray.wait(self.refs, num_returns=1)
        return self.ray.get(ready[0])

    @property
    def running(self) -> int:
        return len(self.refs)


@contextmanager
def _ray_executor(backend: Backend, execute: Execute) -> Iterator[Executor]:
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--backend ray needs Ray: pip install 'icf_jax[cluster]' (or pip install ray)"
        ) from None
    started = not ray.is_initialized()
    if started:
        options: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False)
        if backend.address is None:
            options["num_cpus"] = backend.workers or os.cpu_count() or 1
        ray.init(address=backend.address, **options)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        yield _RayExecutor(ray, execute, backend.workers or cpus)
    finally:
        if started:
            ray.shutdown()
