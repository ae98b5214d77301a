"""The Ray backend of `icf bench`: a real local Ray (2 CPUs), against the local process pool."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

ray = pytest.importorskip(
    "ray", reason="the cluster extra is not installed (pip install '.[cluster]'): Ray tests skip"
)

from icf_jax.bench.backends import Backend  # noqa: E402
from icf_jax.bench.runs import RunLog  # noqa: E402
from icf_jax.bench.suite import bench_random  # noqa: E402

# what a lockstep run determines (timings and the host differ between backends)
OUTCOME = ("method", "problem", "seed", "success", "reason", "duration", "path_length",
           "min_clearance", "final_position_error", "steps", "ee_path")  # fmt: skip


def _outcomes(records: list[dict]) -> dict:
    return {(r["method"], r["problem"]): tuple(r[k] for k in OUTCOME) for r in records}


def _task_workers() -> list[int]:
    out = subprocess.run(["pgrep", "-f", "^ray::_ray_task"], capture_output=True, text=True,
                         check=False)  # fmt: skip
    return [int(x) for x in out.stdout.split()]


@pytest.mark.slow
def test_a_killed_ray_worker_loses_no_run_and_ray_gives_the_process_pools_records(tmp_path):
    """SIGKILL to a Ray worker while it runs a job: Ray resubmits the task, the suite completes
    and every run is recorded exactly once, with the records the local process pool gives for
    the same runs (one test, so the suite starts Ray once)."""
    ray_out = tmp_path / "ray"
    cmd = [sys.executable, "-m", "icf_jax.cli", "bench", "random", "--n", "3", "--methods",
           "apf", "--time-limit", "1", "--backend", "ray", "--jobs", "2", "--out",
           str(ray_out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        end = time.time() + 300
        while not _task_workers() and time.time() < end and proc.poll() is None:
            time.sleep(0.2)
        victims = _task_workers()
        assert victims, "no Ray worker ran a task"
        time.sleep(2.0)  # into the run (its imports and compilation)
        os.kill(victims[0], signal.SIGKILL)
        out, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out[-2000:]
    assert "--backend ray --jobs 2" in json.loads((ray_out / "random.json").read_text())["command"]
    records = RunLog(ray_out / "runs.jsonl").records
    keys = [(r["method"], r["problem"], r["seed"]) for r in records]
    assert sorted(keys) == [("apf", f"random{i}", 0) for i in range(3)]
    pool = bench_random(
        3, methods=["apf"], time_limit=1.0, out=tmp_path / "pool", backend=Backend("local", 2)
    )
    assert "--jobs 2" in pool["command"] and not ray.is_initialized()
    assert _outcomes(RunLog(tmp_path / "pool" / "runs.jsonl").records) == _outcomes(records)
