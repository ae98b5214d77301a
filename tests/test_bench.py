"""The benchmark suites, small: report structure and values against the run records."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import MBM, run_icf

from icf_jax.bench.ablation import markdown as ablation_markdown
from icf_jax.bench.ablation import summarize as ablation_summary
from icf_jax.bench.runs import RunLog, failure_cause
from icf_jax.bench.suite import bench_mbm, bench_random, wilson
from icf_jax.bench.table import PAPER, bench_table


def test_wilson_interval_matches_the_textbook_values():
    lo, hi = wilson(8, 10)  # Wilson 95 % for 8/10: 0.490-0.943
    assert abs(lo - 0.4902) < 5e-4 and abs(hi - 0.9433) < 5e-4
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0


def test_failure_causes():
    base = {"success": False, "at_joint_limit": False, "planner": {}}
    assert failure_cause({**base, "success": True, "reason": "success"}) == "success"
    assert failure_cause({**base, "reason": "collision"}) == "collision"
    assert failure_cause({**base, "reason": "stalled", "at_joint_limit": True}) == "joint limit"
    assert failure_cause({**base, "reason": "no global plan (no path)"}) == "no global plan"
    icf = {"plan_requests": 4, "plan_results": {"no path": 4}}
    assert failure_cause({**base, "reason": "timeout", "planner": icf}) == "no global plan"


def test_ablation_report_from_run_records():
    """Per variant: successes with Wilson intervals, per-scene counts, failures by cause and
    the mean path length over the successes, on both parts."""

    def rec(method, problem, seed, ok, length=1.0, cause="collision"):
        return {"method": method, "problem": problem, "seed": seed, "success": ok,
                "cause": "success" if ok else cause, "path_length": length,
                "duration": 2 * length}  # fmt: skip

    scenes = [
        rec("icf-prm", "static1", 0, True, 1.0),
        rec("icf-prm", "static1", 1, True, 2.0),
        rec("icf-prm", "complex", 0, False),
        rec("icf-prm@paper", "static1", 0, False, cause="stalled"),
        rec("icf-prm@paper", "static1", 1, True, 3.0),
    ]
    random = [rec("icf-prm", "random0", 0, True, 0.5), rec("icf-prm@paper", "random0", 0, False)]
    rows = {
        r["variant"]: r for r in ablation_summary(scenes, random, "icf-prm", ["default", "paper"])
    }
    d, p = rows["default"], rows["paper"]
    assert (d["scenes"]["successes"], d["scenes"]["runs"]) == (2, 3)
    assert d["scenes"]["ci95"] == pytest.approx(list(wilson(2, 3)))
    assert d["scenes"]["length_m"] == pytest.approx(1.5) and d["per_scene"] == {
        "static1": 2,
        "complex": 0,
    }
    assert d["scenes"]["failures"] == {"collision": 1} and d["random"]["successes"] == 1
    assert p["scenes"]["failures"] == {"stalled": 1} and p["random"]["failures"] == {"collision": 1}
    md = ablation_markdown(list(rows.values()))
    lo, hi = wilson(2, 3)
    assert f"| default | 2/3 ({100 * lo:.0f}-{100 * hi:.0f} %) | 1.50 | 2 | 0 |" in md
    assert md.splitlines()[-1].endswith("| collision 1, stalled 1 |")


@pytest.mark.slow
def test_table_small(tmp_path):
    report = bench_table(
        tmp_path, methods=("apf", "stomp"), scenarios=("static1",), successes=2, max_attempts=3
    )
    rows = {r["method"]: r for r in report["rows"]}
    log = RunLog(tmp_path / "runs.jsonl")
    assert rows["apf"]["runs"] == 1  # deterministic: once
    stomp = [r for r in log.records if r["method"] == "stomp"]
    wins = sum(r["success"] for r in stomp)
    # until 2 successes, at most 3 attempts: 2 runs exactly when the first two succeeded
    assert 2 <= len(stomp) <= 3 and rows["stomp"]["successes"] == wins
    assert (len(stomp) == 2) == (stomp[0]["success"] and stomp[1]["success"])
    assert rows["stomp"]["iteration_is_planning"] and not rows["apf"]["iteration_is_planning"]
    ok = [r for r in stomp if r["success"]]
    assert rows["stomp"]["length_m"] == pytest.approx(np.mean([r["path_length"] for r in ok]))
    for r in log.records:  # success means the goal was reached without a collision
        assert r["success"] == (r["cause"] == "success")
        if r["success"]:
            assert r["min_clearance"] > 0 and r["final_position_error"] <= 0.01
    assert rows["apf"]["paper"] == PAPER[("static1", "apf")]
    md = (tmp_path / "table.md").read_text()
    assert "| static1 | apf |" in md and "1.65 | 17.81 | True | 0.020" in md
    with open(tmp_path / "table.csv") as f:
        assert [r["method"] for r in csv.DictReader(f)] == ["apf", "stomp"]
    assert json.loads((tmp_path / "table.json").read_text())["rows"][0]["method"] == "apf"
    assert (tmp_path / "paths.png").stat().st_size > 10_000
    # resumable: a second call runs nothing new
    again = bench_table(
        tmp_path,
        methods=("apf", "stomp"),
        scenarios=("static1",),
        successes=2,
        max_attempts=3,
        figure=False,
    )
    assert len(RunLog(tmp_path / "runs.jsonl").records) == len(log.records)
    assert again["rows"] == report["rows"]


@pytest.mark.slow
def test_random_suite_never_reports_success_without_time_to_move(tmp_path):
    # 0.3 s is too short to reach any generated goal (>= 0.3 m away at <= 0.25 m/s)
    report = bench_random(2, seed=5, methods=("apf",), out=tmp_path, time_limit=0.3)
    (row,) = report["rows"]
    assert row["runs"] == 2 and row["successes"] == 0 and row["success_rate"] == 0.0
    assert row["causes"]["timeout"] == 2
    assert row["ci95"] == pytest.approx(list(wilson(0, 2)))
    assert "| apf | 2 | 0.0 % |" in (tmp_path / "random.md").read_text()


@pytest.mark.slow
def test_mbm_suite_one_problem_per_family(tmp_path):
    report = bench_mbm(MBM, methods=("rrtconnect",), first=1, out=tmp_path)
    families = {r["group"].split("/")[0] for r in report["rows"]}
    assert families == {"bookshelf_small_panda", "box_panda", "table_pick_panda"}
    log = RunLog(tmp_path / "runs.jsonl")
    assert sorted(r["problem"] for r in log.records) == [
        "bookshelf_small_panda/scene0001",
        "box_panda/scene0001",
        "table_pick_panda/scene0001",
    ]
    assert report["overall"][0]["runs"] == 3
    assert report["overall"][0]["successes"] == sum(r["success"] for r in log.records)


@pytest.mark.slow
def test_cli_bench_errors(tmp_path):
    bad = run_icf("bench", "random", "--n", "0", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--n: expected an integer >= 1, got '0'" in bad.stderr
    bad = run_icf("bench", "table", "--methods", "nope", "--out", str(tmp_path))
    assert bad.returncode == 2 and "unknown method 'nope'" in bad.stderr
    bad = run_icf("bench", "mbm", str(tmp_path / "missing"), "--out", str(tmp_path))
    assert bad.returncode == 2 and "not a folder" in bad.stderr
    bad = run_icf("bench", "ablation", "--variants", "no-idea", "--out", str(tmp_path))
    assert bad.returncode == 2 and "invalid choice: 'no-idea'" in bad.stderr


def test_problem_selection_and_urdf_lookup(tmp_path):
    from icf_jax.bench.suite import select_problems
    from icf_jax.world.mbm import default_mbm_urdf

    files = list(range(20))
    assert select_problems(files, first=3) == [0, 1, 2]
    a = select_problems(files, sample=5, seed=1)
    assert a == select_problems(files, sample=5, seed=1) and a == sorted(a) and len(set(a)) == 5
    assert a != select_problems(files, sample=5, seed=2)
    assert select_problems(files) == files
    with pytest.raises(ValueError, match="--first must be >= 1, got 0"):
        select_problems(files, first=0)
    with pytest.raises(ValueError, match="not both"):
        select_problems(files, first=2, sample=2)
    # beside the problems folder, then above it; an error naming where it looked
    problems = tmp_path / "a" / "b" / "problems"
    problems.mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="looked for panda_mbm/panda_spherized.urdf"):
        default_mbm_urdf(problems)
    above = tmp_path / "a" / "panda_mbm" / "panda_spherized.urdf"
    above.parent.mkdir()
    above.write_text("<robot/>")
    assert default_mbm_urdf(problems) == above
    beside = problems / "panda_mbm" / "panda_spherized.urdf"
    beside.parent.mkdir()
    beside.write_text("<robot/>")
    assert default_mbm_urdf(problems) == beside


def _children(pid: int) -> list[int]:
    """Worker processes (multiprocessing spawn) whose parent is ``pid``, from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and "spawn_main" in cmd:
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_bench_workers_end_with_a_killed_parent(tmp_path):
    """`icf bench ... --jobs 2` killed with SIGKILL: its worker processes end too (within a
    few seconds), instead of running on for minutes at full CPU."""
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "icf_jax.cli", "bench", "random", "--n", "6", "--methods", "cf"]
    cmd += ["--jobs", "2", "--out", str(tmp_path / "b")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline:
            time.sleep(0.5)
            workers = _children(proc.pid)
        assert len(workers) == 2, "the bench did not start its two workers"
        time.sleep(3.0)  # past the workers' start-up
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(map(_alive, workers)), "workers outlived their parent"
    finally:
        proc.kill()
        for pid in _children(proc.pid):
            os.kill(pid, signal.SIGKILL)
