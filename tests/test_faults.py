"""Faults injected into real runs: damaged logs, killed and stopped processes, an OMPL solve that
raises, a worker that never answers, SIGTERM. Nothing is lost or left behind."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import icf_jax as ij
from icf_jax.bench.runs import RunLog
from icf_jax.global_planning import worker as worker_module
from icf_jax.global_planning.ompl_plan import PlanRequest
from icf_jax.global_planning.worker import PlannerWorker
from icf_jax.viz.replay import load_run


def _record(problem: str, seed: int = 0) -> dict:
    return {"method": "apf", "problem": problem, "seed": seed, "success": False}


def test_a_cut_log_is_repaired_on_open(tmp_path, capsys):
    """A killed writer leaves half a line: the resume previously appended its next record to the
    fragment, losing both. Now the fragment is moved aside and the log rewritten whole."""
    path = tmp_path / "runs.jsonl"
    whole = [json.dumps(_record(f"random{i}")) for i in range(2)]
    path.write_text("\n".join(whole) + "\n" + whole[0][:17])  # no newline: cut mid-record
    log = RunLog(path)
    assert "kept 2 whole records, moved 1 damaged line(s)" in capsys.readouterr().out
    assert [r["problem"] for r in log.records] == ["random0", "random1"]
    assert (tmp_path / "runs.jsonl.damaged").read_text() == whole[0][:17] + "\n"
    log.append(_record("random2"))
    again = RunLog(path)  # every line parses: nothing damaged, nothing repeated
    assert capsys.readouterr().out == ""
    assert [r["problem"] for r in again.records] == ["random0", "random1", "random2"]
    # a record written twice (e.g. by two resumed copies) is kept once
    path.write_text(path.read_text() + whole[1] + "\n")
    assert len(RunLog(path).records) == 3 and "1 duplicate(s)" in capsys.readouterr().out


def _wait_for(predicate, timeout: float, what: str):
    end = time.time() + timeout
    while time.time() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True, check=False)
    return [int(x) for x in out.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_killed_bench_resumes_to_exactly_the_uninterrupted_set(tmp_path):
    """`icf bench random` killed with SIGKILL after its first record, its log's end cut as a
    killed writer leaves it, then resumed: the same (method, problem, seed) set as an
    uninterrupted run, each once."""
    cmd = [sys.executable, "-m", "icf_jax.cli", "bench", "random", "--n", "3", "--methods",
           "apf", "--time-limit", "1", "--out", str(tmp_path)]  # fmt: skip
    log = tmp_path / "runs.jsonl"
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for(lambda: log.exists() and log.read_text().count("\n") >= 1, 300, "a record")
    finally:
        proc.kill()
        proc.wait()
    with log.open("a") as f:
        f.write('{"method": "apf", "problem": "rand')  # the half line of a killed writer
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    assert "repaired" in done.stdout
    keys = [(r["method"], r["problem"], r["seed"]) for r in RunLog(log).records]
    assert sorted(keys) == [("apf", f"random{i}", 0) for i in range(3)]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_ending_icf_run_leaves_no_process_and_keeps_the_run(tmp_path, how):
    """SIGTERM: `icf run` ends with exit 130, a one-line message and the run so far saved
    (reason "interrupted"); SIGKILL: its OMPL worker ends too (it once lived on at 66 % CPU)."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "icf_jax.cli", "run", "static2-compact",
           "--method", "icf-rrtconnect", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(iter(proc.stderr.readline, "")))
    reader.start()
    # the progress bar has counted steps: the simulation loop is running
    _wait_for(lambda: re.search(r"\| *[1-9]\d*/\d+ \[", "".join(err)), 600, "the loop")
    worker = _children(proc.pid)[0]
    os.kill(proc.pid, getattr(signal, how))
    proc.wait(timeout=120)
    reader.join(timeout=10)
    _wait_for(lambda: not _alive(worker), 10, "the worker to end")
    if how == "SIGTERM":
        last = "".join(err).strip().splitlines()[-1]
        assert proc.returncode == 130, last
        assert "icf: interrupted at t = " in last
        run = load_run(out)
        assert run["reason"] == "interrupted" and len(run["t"]) > 1
    else:
        assert proc.returncode == -signal.SIGKILL


def _request(rid: int, planner: str = "rrtconnect", budget: float = 2.0) -> PlanRequest:
    sc = ij.load_scenario("static1-compact")
    return PlanRequest(sc.robot, sc.obstacles, tuple(sc.q_start), tuple(sc.q_goal), planner,
                       budget, request_id=rid)  # fmt: skip


@pytest.mark.slow
def test_worker_faults_an_exception_a_stop_and_a_silent_start(monkeypatch):
    with PlannerWorker() as w:
        # an OMPL solve that raises (an unknown planner slipped past validation): reported as an
        # error response; the same worker plans the next request
        bad = _request(1)
        object.__setattr__(bad, "planner", "astar")
        w.submit(bad)
        res = w.wait(timeout=120)
        assert res is not None and res.status.startswith("error:") and "astar" in res.status
        pid = w.pid
        w.submit(_request(2))
        res = w.wait(timeout=60)
        assert res is not None and res.solved and w.pid == pid and w.restarts == 0
        # a stopped worker (SIGSTOP) misses its deadline: killed, restarted, reported
        w.submit(_request(3, "rrtstar", 5.0), deadline=1.0)
        os.kill(pid, signal.SIGSTOP)
        res = w.wait(timeout=60)
        assert res is not None and res.status == "timeout" and w.restarts == 1
        assert not _alive(pid)
    # a worker that never answers its first message (stopped before it is ready)
    monkeypatch.setattr(worker_module, "STARTUP", 1.0)
    with PlannerWorker() as w:
        os.kill(w.pid, signal.SIGSTOP)
        silent = w.pid
        w.submit(_request(4), deadline=0.5)
        t0 = time.perf_counter()
        res = w.wait(timeout=60)
        assert res is not None and res.status == "timeout"
        assert time.perf_counter() - t0 < 10 and not _alive(silent)
        w.submit(_request(5))
        res = w.wait(timeout=120)
        assert res is not None and res.solved
    assert np.isfinite(res.planning_time)
