"""The OMPL pre-planner in its own process (OMPL's bindings hold the GIL during ``solve()``).

Protocol: the parent sends a :class:`PlanRequest` through a pipe, the worker answers with a
:class:`PlanResponse`; one request at a time. The parent never blocks unless it asks to
(:meth:`PlannerWorker.wait`): :meth:`PlannerWorker.poll` returns at once. A request that has not
been answered by its deadline (time budget + ``grace`` by default, counted from when a freshly
started worker reports that it is ready) is abandoned: the worker is
killed and restarted and a ``timeout`` response is returned; a worker that dies mid-plan is
detected, restarted, and reported as ``crashed``. The caller carries on with its current agents
(or the fallback) meanwhile.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from multiprocessing.connection import Connection

from .ompl_plan import PlanRequest, PlanResponse

READY = "ready"
STARTUP = 60.0  # s a fresh worker may take to import its modules before deadlines count


def _serve(inbox: Connection, outbox: Connection, seed: int) -> None:
    from ompl import util as ou

    from .ompl_plan import plan

    ou.RNG.setSeed(seed + 1)  # OMPL's sampling (its seed must be > 0); PRM stays timing-dependent
    outbox.send(READY)  # imports done: deadlines count from here

    while True:
        try:
            request = inbox.recv()
        except EOFError:
            break
        if request is None:
            break
        try:
            response = plan(request)
        except Exception as err:  # reported to the parent, the worker stays up
            response = PlanResponse(
                request.request_id, f"error: {err!r}", None, 0.0, 0, 0.0, request.planner
            )
        outbox.send(response)
    os._exit(0)  # skip interpreter teardown (OMPL's bindings report leaks at exit)


class PlannerWorker:
    """A restartable OMPL worker process (see the module docstring)."""

    def __init__(self, grace: float = 2.0, seed: int = 0):
        self.grace = grace
        self.seed = seed
        self.process: subprocess.Popen | None = None
        self.conn: Connection | None = None  # responses
        self.outbox: Connection | None = None  # requests
        self.pending: PlanRequest | None = None
        self.deadline = 0.0
        self.sent_at = 0.0
        self.restarts = 0
        self.ready = False
        self.limit = 0.0
        self.failures: list[str] = []
        self._start()

    def _start(self) -> None:
        # a fresh interpreter (``python -m``) rather than multiprocessing: it works the same from
        # scripts without a main guard, notebooks and the test runner
        req_r, req_w = os.pipe()
        res_r, res_w = os.pipe()
        self.process = subprocess.Popen(
            [sys.executable, "-m", __name__, str(req_r), str(res_w), str(self.seed)],
            pass_fds=(req_r, res_w),
            stdin=subprocess.DEVNULL,
        )
        os.close(req_r)
        os.close(res_w)
        self.ready = False
        self.outbox = Connection(req_w, readable=False)
        self.conn = Connection(res_r, writable=False)

    def _alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def _stop(self) -> None:
        if self._alive():
            assert self.process is not None
            self.process.kill()
            self.process.wait(timeout=5)
        for c in (self.conn, self.outbox):
            if c is not None:
                c.close()
        self.conn = self.outbox = None

    def restart(self) -> None:
        """Kill the worker (if alive) and start a fresh one."""
        self._stop()
        self.pending = None
        self.restarts += 1
        self.seed += 1  # a restarted worker does not replay the sampling that failed
        self._start()

    @property
    def busy(self) -> bool:
        return self.pending is not None

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def submit(self, request: PlanRequest, deadline: float | None = None) -> None:
        """Send ``request``; it is abandoned after ``deadline`` s (default: budget + grace)."""
        if self.pending is not None:
            raise RuntimeError("the worker is busy; poll() until its response arrives")
        assert self.outbox is not None
        self.sent_at = time.perf_counter()
        self.limit = request.time_budget + self.grace if deadline is None else deadline
        self.deadline = self.sent_at + self.limit + (0.0 if self.ready else STARTUP)
        try:
            self.outbox.send(request)
        except (BrokenPipeError, OSError):
            self.pending = request
            self.failures.append("crashed")
            self.restart()
            self.outbox.send(request)
        self.pending = request

    def _failed(self, status: str) -> PlanResponse:
        request = self.pending
        assert request is not None
        elapsed = time.perf_counter() - self.sent_at
        self.failures.append(status)
        self.restart()
        return PlanResponse(request.request_id, status, None, elapsed, 0, 0.0, request.planner)

    def poll(self) -> PlanResponse | None:
        """The response if it is there, a failure response if the worker died or ran out of
        time, else None; never blocks."""
        if self.pending is None:
            return None
        assert self.conn is not None
        try:
            while self.conn.poll():
                response = self.conn.recv()
                if response == READY:  # the deadline counts from when the worker can plan
                    self.ready = True
                    self.deadline = max(self.sent_at, time.perf_counter()) + self.limit
                    continue
                self.pending = None
                return response
        except (EOFError, OSError):
            return self._failed("crashed")
        if not self._alive():
            return self._failed("crashed")
        if time.perf_counter() > self.deadline:
            return self._failed("timeout")
        return None

    def wait(self, timeout: float | None = None) -> PlanResponse | None:
        """Block until :meth:`poll` has an answer (or ``timeout`` s passed: None)."""
        end = None if timeout is None else time.perf_counter() + timeout
        while True:
            response = self.poll()
            if response is not None or self.pending is None:
                return response
            if end is not None and time.perf_counter() > end:
                return None
            assert self.conn is not None
            self.conn.poll(0.01)

    def close(self) -> None:
        if self.process is None:
            return
        try:
            if self.pending is None and self.outbox is not None:
                self.outbox.send(None)
                self.process.wait(timeout=2)
        except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
            pass
        self._stop()
        self.process = None

    def __enter__(self) -> PlannerWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


if __name__ == "__main__":
    _serve(
        Connection(int(sys.argv[1]), writable=False),
        Connection(int(sys.argv[2]), readable=False),
        int(sys.argv[3]),
    )
