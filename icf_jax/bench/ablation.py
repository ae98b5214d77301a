"""``icf bench ablation``: which of this library's departures from the paper earns which success.

ICF-PRM runs in the default profile, in each ablation variant (``planners.profile.ABLATIONS``:
the default with one group of its departures as the paper has them) and in the paper profile, on
the five scenarios x ``seeds`` seeds (``icf bench table`` with exactly ``seeds`` runs per cell)
and on ``n`` randomized scenarios (``icf bench random``). Both suites keep their own resumable
run logs under the output folder (``scenes/``, ``random/``); ``ablation.md`` and
``ablation.json`` give per variant the success on each part with its 95 % Wilson interval, and
the mean path length and duration over the successes.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write_text
from ..planners.profile import ABLATION_VARIANTS
from .backends import LOCAL, Backend
from .report import run_report
from .runs import RunLog
from .suite import bench_random, wilson
from .table import SCENARIOS, bench_table


def _part(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in records if r["success"]]
    lo, hi = wilson(len(ok), len(records))
    causes: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            causes[r["cause"]] = causes.get(r["cause"], 0) + 1
    return {
        "runs": len(records),
        "successes": len(ok),
        "ci95": [lo, hi],
        "failures": causes,
        "length_m": float(np.mean([r["path_length"] for r in ok])) if ok else None,
        "duration_s": float(np.mean([r["duration"] for r in ok])) if ok else None,
    }


def summarize(
    scene_records: Sequence[dict[str, Any]],
    random_records: Sequence[dict[str, Any]],
    method: str,
    names: Sequence[str],
) -> list[dict[str, Any]]:
    """One row per variant: its scenes part, each scene's successes, its randomized part."""
    rows = []
    for name in names:
        label = f"{method}@{name}" if name != "default" else method
        scenes = [r for r in scene_records if r["method"] == label]
        per_scene = {
            s: sum(r["success"] for r in scenes if r["problem"] == s)
            for s in dict.fromkeys(r["problem"] for r in scenes)
        }
        rows.append(
            {
                "variant": name,
                "method": label,
                "scenes": _part(scenes),
                "per_scene": per_scene,
                "random": _part([r for r in random_records if r["method"] == label]),
            }
        )
    return rows


def _cell(part: dict[str, Any]) -> str:
    if not part["runs"]:
        return "- | -"
    lo, hi = part["ci95"]
    rate = f"{part['successes']}/{part['runs']} ({100 * lo:.0f}-{100 * hi:.0f} %)"
    length = "-" if part["length_m"] is None else f"{part['length_m']:.2f}"
    return f"{rate} | {length}"


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    scenes = list(dict.fromkeys(s for r in rows for s in r["per_scene"]))
    lines = [
        "| variant | scenes: success (95 % CI) | length [m] | "
        + " | ".join(scenes)
        + " | random: success (95 % CI) | length [m] | failures (scenes + random) |",
        "|---|---|---:|" + "---:|" * len(scenes) + "---|---:|---|",
    ]
    for r in rows:
        fails: dict[str, int] = {}
        for part in (r["scenes"], r["random"]):
            for k, v in part["failures"].items():
                fails[k] = fails.get(k, 0) + v
        lines.append(
            f"| {r['variant']} | {_cell(r['scenes'])} | "
            + " | ".join(str(r["per_scene"].get(s, "-")) for s in scenes)
            + f" | {_cell(r['random'])} | "
            + (", ".join(f"{k} {v}" for k, v in sorted(fails.items())) or "none")
            + " |"
        )
    return "\n".join(lines)


def bench_ablation(
    out: str | Path = "out/bench-ablation",
    *,
    seeds: int = 10,
    n: int = 200,
    method: str = "icf-prm",
    names: Sequence[str] | None = None,
    scenarios: Sequence[str] = SCENARIOS,
    budget: float = 0.5,
    backend: Backend = LOCAL,
    robot: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) the ablation and write its report; returns the report dict. ``n = 0``
    leaves the randomized part out. ``robot``: an embedded robot's name to pose the scenarios
    and generate the problems for (default: the Panda)."""
    from ..planners.registry import METHODS

    if method not in METHODS or not method.startswith("icf-"):
        raise ValueError(f"the ablation varies an ICF method, got {method!r}")
    names = list(names) if names is not None else list(ABLATION_VARIANTS)
    unknown = [v for v in names if v not in list(ABLATION_VARIANTS)]
    if unknown:
        raise ValueError(f"unknown variants {unknown}; expected some of {list(ABLATION_VARIANTS)}")
    if seeds < 1 or n < 0:
        raise ValueError(f"need seeds >= 1 and n >= 0, got seeds={seeds}, n={n}")
    out = Path(out)
    labels = [f"{method}@{v}" if v != "default" else method for v in names]
    t0 = time.perf_counter()
    bench_table(
        out / "scenes",
        methods=labels,
        scenarios=scenarios,
        successes=seeds,
        max_attempts=seeds,
        budget=budget,
        backend=backend,
        figure=False,
        robot=robot,
    )
    scene_records = [
        r
        for r in RunLog(out / "scenes" / "runs.jsonl").records
        if r["problem"] in scenarios and r["seed"] < seeds
    ]
    random_records: list[dict[str, Any]] = []
    if n:
        bench_random(
            n, methods=labels, out=out / "random", budget=budget, backend=backend, robot=robot
        )
        problems = {f"random{i}" for i in range(n)}
        random_records = [
            r for r in RunLog(out / "random" / "runs.jsonl").records if r["problem"] in problems
        ]
    rows = summarize(scene_records, random_records, method, names)
    command = (
        f"icf bench ablation --seeds {seeds} --n {n} --method {method} --budget {budget} "
        f"{backend.describe()}" + (f" --robot {robot}" if robot else "")
    )
    report = {**run_report(command, t0, [*scene_records, *random_records]), "rows": rows}
    atomic_write_text(out / "ablation.md", markdown(rows) + "\n")
    atomic_write_text(out / "ablation.json", json.dumps(report, indent=1) + "\n")
    return report
