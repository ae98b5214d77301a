"""``icf bench random`` and ``icf bench mbm``: many problems, each method once per problem.

The randomized suite draws problems from :func:`~icf_jax.world.generator.random_scenario` with
seeds ``seed .. seed + n - 1``; the MotionBenchMaker suite reads scene/request pairs from a folder
of problem families (``PATH/FAMILY/sceneNNNN.yaml``), the first ``first`` of each (or a seeded
sample), with the
MotionBenchMaker Panda. Each method runs once per problem (run seed 0) in lockstep mode; records
go to ``runs.jsonl`` in the output folder as they finish (resumable). The report gives per method
(and family) the success rate with its 95 % Wilson interval, the failure causes, and the means of
path length and duration over the successes.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write_text
from .backends import LOCAL, Backend
from .report import run_report
from .runs import CAUSES, RunLog, run_jobs, run_method

RANDOM_METHODS = ("apf", "cf", "cfp", "icf-prm")
MBM_METHODS = ("apf", "cf", "cfp", "icf-rrtconnect", "rrtconnect")


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % for the default z)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(records: Sequence[dict[str, Any]], group: str = "method") -> list[dict[str, Any]]:
    """Rows per ``group`` ("method" or "family/method"): rate, interval, causes, means."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        key = r["method"] if group == "method" else f"{r['family']}/{r['method']}"
        groups.setdefault(key, []).append(r)
    rows = []
    for key, rs in sorted(groups.items()):
        ok = [r for r in rs if r["success"]]
        lo, hi = wilson(len(ok), len(rs))
        causes = {c: sum(r["cause"] == c for r in rs) for c in CAUSES if c != "success"}
        rows.append(
            {
                "group": key,
                "runs": len(rs),
                "successes": len(ok),
                "success_rate": len(ok) / len(rs),
                "ci95": [lo, hi],
                "causes": causes,
                "length_m": float(np.mean([r["path_length"] for r in ok])) if ok else None,
                "duration_s": float(np.mean([r["duration"] for r in ok])) if ok else None,
                "iteration_ms": float(np.median([r["iteration_ms_median"] for r in rs])),
                "wall_s": float(sum(r["wall_s"] for r in rs)),
            }
        )
    return rows


def markdown(rows: Sequence[dict[str, Any]], what: str = "method") -> str:
    causes = [c for c in CAUSES if c != "success"]
    lines = [
        f"| {what} | runs | success | 95 % CI | " + " | ".join(causes) + " | length [m] "
        "| duration [s] | iteration [ms] |",
        "|---|---:|---:|---|" + "---:|" * len(causes) + "---:|---:|---:|",
    ]
    for r in rows:
        length = "-" if r["length_m"] is None else f"{r['length_m']:.2f}"
        duration = "-" if r["duration_s"] is None else f"{r['duration_s']:.2f}"
        lines.append(
            f"| {r['group']} | {r['runs']} | {100 * r['success_rate']:.1f} % "
            f"| {100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f} % | "
            + " | ".join(str(r["causes"][c]) for c in causes)
            + f" | {length} | {duration} | {r['iteration_ms']:.3f} |"
        )
    return "\n".join(lines)


def _check_methods(methods: Sequence[str]) -> None:
    """Every method known (``METHOD@PROFILE`` labels: the profile known too)."""
    from ..planners.profile import PROFILES
    from ..planners.registry import GLOBAL_METHODS, METHODS
    from .runs import known_label

    bad = [m for m in methods if not known_label(m)]
    if bad:
        raise ValueError(
            f"unknown methods {bad}; expected some of {sorted(METHODS) + sorted(GLOBAL_METHODS)}"
            f", optionally as METHOD@PROFILE with a profile of {sorted(PROFILES)}"
        )


# -- randomized suite ---------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _random_scenario(seed: int, time_limit: float, robot: str | None = None):
    from ..robot.source import robot_source
    from ..world.generator import random_scenario

    source = None if robot is None else robot_source(robot)
    return random_scenario(seed, time_limit=time_limit, robot=source)


def _random_job(
    method: str,
    problem: str,
    seed: int,
    time_limit: float,
    budget: float,
    refine: int,
    robot: str | None = None,
) -> dict[str, Any]:
    scenario = _random_scenario(int(problem.removeprefix("random")), time_limit, robot)
    record = run_method(method, scenario, seed, budget, refine)
    record.update(problem=problem, family="random", robot=robot)
    return record


def bench_random(
    n: int,
    seed: int = 0,
    *,
    methods: Sequence[str] = RANDOM_METHODS,
    out: str | Path = "out/bench-random",
    time_limit: float = 60.0,
    budget: float = 0.5,
    backend: Backend = LOCAL,
    refine: int = 0,
    robot: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) the randomized suite and write ``random.md``/``random.json``; with
    ``refine`` the agent planners refine their best agent (methods recorded as ``M+refineN``);
    ``robot``: an embedded robot's name to generate the problems for (default: the Panda)."""
    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    _check_methods(methods)
    if robot is not None:
        from ..robot.source import robot_source

        robot_source(robot)  # an unknown name: one message before any run starts
    out = Path(out)
    log = RunLog(out / "runs.jsonl")
    others = sorted({str(r.get("robot")) for r in log.records} - {str(robot)})
    if others:
        raise ValueError(f"{out} holds runs of robot {others[0]}, not {robot}; use another --out")
    done = log.done()
    problems = [f"random{seed + i}" for i in range(n)]
    # problem-major order: with several workers, the methods of one problem run side by side
    label = {m: f"{m}+refine{refine}" if refine else m for m in methods}
    jobs = [(m, p, 0) for p in problems for m in methods if (label[m], p, 0) not in done]
    t0 = time.perf_counter()
    job = functools.partial(
        _random_job, time_limit=time_limit, budget=budget, refine=refine, robot=robot
    )
    run_jobs(jobs, job, log, backend=backend, desc="bench random")
    wanted = set(label.values()) | set(methods)
    records = [r for r in log.records if r["problem"] in problems and r["method"] in wanted]
    rows = summarize(records)
    command = (
        f"icf bench random --n {n} --seed {seed} --methods {' '.join(methods)} "
        f"--time-limit {time_limit} {backend.describe()}"
        + (f" --refine {refine}" if refine else "")
        + (f" --robot {robot}" if robot else "")
    )
    report = {**run_report(command, t0, records), "rows": rows}
    atomic_write_text(out / "random.md", markdown(rows) + "\n")
    atomic_write_text(out / "random.json", json.dumps(report, indent=1) + "\n")
    return report


# -- MotionBenchMaker suite ---------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _mbm_robot(urdf: str):
    from ..robot.source import mbm_panda

    return mbm_panda(urdf)


def _mbm_scenario(root: str, problem: str, urdf: str):
    from ..world.mbm import load_mbm_problem

    family, number = problem.split("/")
    folder = Path(root) / family
    scene = folder / f"{number}.yaml"
    request = folder / f"{number.replace('scene', 'request', 1)}.yaml"
    return load_mbm_problem(scene, request, _mbm_robot(urdf))


def _mbm_job(
    method: str, problem: str, seed: int, root: str, urdf: str, budget: float
) -> dict[str, Any]:
    family = problem.split("/", maxsplit=1)[0]
    record = run_method(method, _mbm_scenario(root, problem, urdf), seed, budget)
    record.update(problem=problem, family=family)
    return record


def select_problems(
    files: Sequence[Any], first: int | None = None, sample: int | None = None, seed: int = 0
) -> list[Any]:
    """The first ``first`` problems of a family, or ``sample`` of them drawn with ``seed``
    (kept in file order), or all of them."""
    if first is not None and sample is not None:
        raise ValueError("give --first or --sample, not both")
    for name, value in (("--first", first), ("--sample", sample)):
        if value is not None and value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    if sample is not None:
        rng = np.random.default_rng(seed)
        keep = np.sort(rng.choice(len(files), size=min(sample, len(files)), replace=False))
        return [files[i] for i in keep]
    return list(files[:first]) if first is not None else list(files)


def bench_mbm(
    path: str | os.PathLike[str],
    *,
    methods: Sequence[str] = MBM_METHODS,
    first: int | None = 10,
    sample: int | None = None,
    seed: int = 0,
    urdf: str | os.PathLike[str] | None = None,
    out: str | Path = "out/bench-mbm",
    budget: float = 0.5,
    backend: Backend = LOCAL,
) -> dict[str, Any]:
    """Run (or resume) the MotionBenchMaker suite and write ``mbm.md``/``mbm.json``: per family
    the first ``first`` problems, or a ``sample`` drawn with ``seed`` (:func:`select_problems`).
    Success as the robometrics evaluator judges it (position within 1 cm, no collision)."""
    from ..world.mbm import MBMError, default_mbm_urdf, mbm_problem_files

    _check_methods(methods)
    if sample is not None:
        first = None
    root = Path(path)
    if not root.is_dir():
        raise MBMError(f"{root}: not a folder of MotionBenchMaker problem families")
    families = sorted(d for d in root.iterdir() if d.is_dir() and any(d.glob("scene*.yaml")))
    if not families:
        raise MBMError(f"{root}: no family folders with sceneNNNN.yaml files")
    if urdf is None:
        try:
            urdf = default_mbm_urdf(root)
        except FileNotFoundError as err:
            raise MBMError(str(err)) from None
    urdf = Path(urdf)
    if not urdf.exists():
        raise MBMError(f"robot URDF {urdf} not found; pass --urdf")
    chosen_files = [select_problems(mbm_problem_files(f), first, sample, seed) for f in families]
    # families interleaved (problem 1 of each, then 2, ...): a suite cut short covers them all
    problems = [
        f"{fam.name}/{files[i][0].stem}"
        for i in range(max(map(len, chosen_files)))
        for fam, files in zip(families, chosen_files, strict=True)
        if i < len(files)
    ]
    # bad problems (a start or goal outside the joint ranges or in collision with this robot's
    # collision model) are input errors, not method failures: left out, and said so
    invalid = {}
    for p in problems:
        try:
            _mbm_scenario(str(root), p, str(urdf))
        except MBMError as err:
            invalid[p] = str(err)
    for why in invalid.values():
        print(f"left out (invalid problem): {why}")
    problems = [p for p in problems if p not in invalid]
    out = Path(out)
    log = RunLog(out / "runs.jsonl")
    done = log.done()
    jobs = [(m, p, 0) for p in problems for m in methods if (m, p, 0) not in done]
    t0 = time.perf_counter()
    job = functools.partial(_mbm_job, root=str(root), urdf=str(urdf), budget=budget)
    run_jobs(jobs, job, log, backend=backend, desc="bench mbm")
    records = [r for r in log.records if r["problem"] in problems and r["method"] in methods]
    rows = summarize(records, group="family")
    overall = summarize(records)
    chosen = f"--sample {sample} --seed {seed}" if sample is not None else f"--first {first}"
    command = f"icf bench mbm {path} {chosen} --methods {' '.join(methods)} {backend.describe()}"
    report = {
        **run_report(command, t0, records),
        "families": [f.name for f in families],
        "invalid_problems": invalid,
        "rows": rows,
        "overall": overall,
    }
    text = markdown(rows, "family/method") + "\n\n" + markdown(overall) + "\n"
    atomic_write_text(out / "mbm.md", text)
    atomic_write_text(out / "mbm.json", json.dumps(report, indent=1) + "\n")
    return report
