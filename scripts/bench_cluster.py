"""How many runs per second the driver of `icf bench` sustains on each backend: `python
scripts/bench_cluster.py --runs 2000` submits trivial jobs (a record like a run's, no simulation)
through the suites' own path (`run_jobs`: executor, run log with its synced appends, progress bar)
on the local process pool and on a local Ray, and writes the table to docs/cluster.md.

This bounds the sweep rate the driver allows, not a simulation's speed: a real run takes seconds
to minutes, so a driver at hundreds of runs per second keeps thousands of workers busy.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from icf_jax.bench.backends import Backend  # noqa: E402
from icf_jax.bench.report import device_description, today, update_section  # noqa: E402
from icf_jax.bench.runs import RunLog, run_jobs  # noqa: E402


def trivial(method: str, problem: str, seed: int) -> dict[str, Any]:
    """A record of a run's size (its keys and a 200-point end-effector path), computed at once."""
    return {"method": method, "problem": problem, "seed": seed, "success": True,
            "reason": "success", "cause": "success", "duration": 1.0, "wall_s": 0.0,
            "ee_path": [[0.1, 0.2, 0.3]] * 200}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    rows = []
    for backend in (Backend("local", args.workers), Backend("ray", args.workers)):
        with tempfile.TemporaryDirectory() as tmp:
            log = RunLog(Path(tmp) / "runs.jsonl")
            jobs = [("noop", f"p{i}", 0) for i in range(args.runs)]
            t0 = time.perf_counter()
            run_jobs(jobs, trivial, log, backend=backend, desc=backend.kind)
            wall = time.perf_counter() - t0
            assert len(RunLog(log.path).records) == args.runs
        rows.append((backend.describe(), args.runs, wall, args.runs / wall))
        print(rows[-1], flush=True)
    body = "\n".join(
        [
            f"`python scripts/bench_cluster.py --runs {args.runs} --workers {args.workers}` — "
            f"{device_description()}; {today()}. Wall time includes starting the workers (and "
            "the local Ray).",
            "",
            "| backend | runs | wall [s] | runs per second |",
            "|---|---:|---:|---:|",
            *(f"| `{d}` | {n} | {w:.1f} | {r:,.0f} |" for d, n, w, r in rows),
        ]
    )
    update_section(Path(__file__).resolve().parents[1] / "docs" / "cluster.md", "driver-rate",
                   body, "Sweeps on a Ray cluster")  # fmt: skip


if __name__ == "__main__":
    main()
