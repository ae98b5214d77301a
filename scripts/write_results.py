"""Copy the benchmark reports from their output folders into docs/results.md.

    python scripts/write_results.py [--table out/bench-table] [--random out/bench-random] \
        [--mbm out/bench-mbm] [--refine out/bench-refine]

Each suite's section (``<!-- bench-SUITE:begin -->`` ... ``end``) is replaced by its report: the
command that made it, machine, date and wall time, then the tables; the table's path figure goes to
docs/img/bench_paths.png. Sections of suites whose folder has no report are left as they are.
``--refine`` is a randomized suite run twice into one folder, without and with ``--refine N``:
its section pairs the two by scene. Every suite's runs (metrics, no paths) are also copied to
docs/data/SUITE-runs.csv, which notebooks/05_benchmarks.ipynb reads.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import numpy as np

from icf_jax.bench.report import update_section
from icf_jax.bench.suite import markdown as suite_markdown
from icf_jax.bench.table import markdown as table_markdown

DOCS = Path(__file__).resolve().parents[1] / "docs"
TITLE = "Benchmark results"


def _header(report: dict) -> str:
    return (
        f"`{report['command']}` — {report['device']}; {report['date']}; "
        f"{report['wall_s_this_call'] / 60:.1f} min of wall time for the last call, "
        f"{report['wall_s_runs'] / 60:.0f} min summed over the runs."
    )


def _partial(log: Path) -> dict:
    """A report of the runs in ``log`` alone (a suite that has not finished)."""
    from icf_jax.bench.runs import RunLog
    from icf_jax.bench.suite import summarize

    records = RunLog(log).records
    hosts = sorted({r.get("host", "not recorded") for r in records})
    return {
        "command": f"(unfinished: the {len(records)} runs in {log})",
        "device": "; ".join(hosts),
        "date": max((r.get("date", "") for r in records), default="") or "2026-12-13",
        "wall_s_this_call": 0.0,
        "wall_s_runs": float(sum(r["wall_s"] for r in records)),
        "rows": summarize(records, group="family"),
        "overall": summarize(records),
    }


RUN_COLUMNS = (
    "problem",
    "family",
    "scenario",
    "method",
    "seed",
    "success",
    "cause",
    "duration",
    "path_length",
    "min_clearance",
    "iteration_ms_median",
    "wall_s",
    "host",
)
PLANNER_COLUMNS = ("best_cost_median", "cycle_ms_median", "refined_added", "refined_in_place")


def export_runs(log: Path, suite: str) -> Path:
    """The runs of ``log`` as docs/data/SUITE-runs.csv (one row per run, no trajectories)."""
    from icf_jax.bench.runs import RunLog

    path = DOCS / "data" / f"{suite}-runs.csv"
    path.parent.mkdir(exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(RUN_COLUMNS + PLANNER_COLUMNS)
        for r in RunLog(log).records:
            planner = r.get("planner") or {}
            writer.writerow(
                [r.get(c, "") for c in RUN_COLUMNS] + [planner.get(c, "") for c in PLANNER_COLUMNS]
            )
    return path


def _mean(values: list) -> str:
    values = [v for v in values if v is not None]
    return f"{np.mean(values):.2f}" if values else "-"


def refine_section(log: Path) -> str:
    """Pairs each method M with M+refineN over the scenes both ran (the same seeds)."""
    from icf_jax.bench.runs import RunLog
    from icf_jax.bench.suite import summarize

    records = RunLog(log).records
    by = {(r["method"], r["problem"]): r for r in records}
    lines = [
        "| method | scenes | success without | success with | only without | only with "
        "| duration [s] without / with | length [m] without / with | selected agent's "
        "predicted cost, median, without / with | agent cycle [ms] without / with |",
        "|---|---:|---:|---:|---:|---:|---|---|---|---|",
    ]
    for refined in sorted({r["method"] for r in records if "+refine" in r["method"]}):
        plain = refined.split("+refine")[0]
        scenes = sorted({p for m, p in by if m == refined} & {p for m, p in by if m == plain})
        pairs = [(by[(plain, p)], by[(refined, p)]) for p in scenes]
        both = [(x, y) for x, y in pairs if x["success"] and y["success"]]

        def arms(stat, rows: list = pairs) -> str:  # "without / with"
            return f"{stat([x for x, _ in rows])} / {stat([y for _, y in rows])}"

        def planner(key: str, agg, digits: int):
            def stat(rs: list) -> str:
                values = np.array([(r.get("planner") or {}).get(key) for r in rs], float)
                return f"{agg(values):.{digits}f}"

            return stat

        lines.append(
            f"| {plain} vs {refined} | {len(scenes)} "
            f"| {sum(x['success'] for x, _ in pairs)} | {sum(y['success'] for _, y in pairs)} "
            f"| {sum(x['success'] and not y['success'] for x, y in pairs)} "
            f"| {sum(y['success'] and not x['success'] for x, y in pairs)} "
            f"| {arms(lambda rs: _mean([r['duration'] for r in rs]), both)} "
            f"| {arms(lambda rs: _mean([r['path_length'] for r in rs]), both)} "
            f"| {arms(planner('best_cost_median', np.nanmedian, 2))} "
            f"| {arms(planner('cycle_ms_median', np.median, 0))} |"
        )
    report = json.loads((log.parent / "random.json").read_text())
    return "\n".join(
        [
            "### Gradient refinement (`icf bench random`, without and with `--refine`)",
            "",
            _header(report),
            "The same scenes and seeds run twice into one folder, without and with refinement "
            "(the plain runs by the same command without `--refine`); durations and lengths are "
            "means over the scenes both solved; the predicted cost is the median over a run's "
            "agent cycles of the selected agent's cost, then the median over the runs.",
            "",
            *lines,
            "",
            suite_markdown(summarize(records)),
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--table", default="out/bench-table")
    parser.add_argument("--random", default="out/bench-random")
    parser.add_argument("--mbm", default="out/bench-mbm")
    parser.add_argument("--refine", default="out/bench-refine")
    args = parser.parse_args()
    doc = DOCS / "results.md"
    table = Path(args.table) / "table.json"
    if table.exists():
        report = json.loads(table.read_text())
        body = "\n".join(
            [
                "### Paper table (`icf bench table`)",
                "",
                _header(report),
                f"Stochastic methods: until {report['successes_wanted']} successes, at most "
                f"{report['max_attempts']} runs; global planners {report['global_budget_s']} s of "
                "planning. Our numbers first, the paper's (Becker et al., table comp_ppa) in the "
                "last four columns; * = planning time.",
                "",
                table_markdown(report["rows"]),
                "",
                "![end-effector paths](img/bench_paths.png)",
            ]
        )
        update_section(doc, "bench-table", body, TITLE)
        shutil.copy(Path(args.table) / "paths.png", DOCS / "img" / "bench_paths.png")
        (DOCS / "data").mkdir(exist_ok=True)
        shutil.copy(table, DOCS / "data" / "table.json")
    for key, folder, name, title, groups in (
        (
            "bench-random",
            args.random,
            "random.json",
            "Randomized suite (`icf bench random`)",
            False,
        ),
        ("bench-mbm", args.mbm, "mbm.json", "MotionBenchMaker (`icf bench mbm`)", 1),
    ):
        path = Path(folder) / name
        if path.exists():
            report = json.loads(path.read_text())
        elif (Path(folder) / "runs.jsonl").exists():  # an unfinished suite: what has run
            report = _partial(Path(folder) / "runs.jsonl")
        else:
            continue
        lines = [f"### {title}", "", _header(report), ""]
        if groups:
            lines += [suite_markdown(report["rows"], "family/method"), ""]
            lines.append(suite_markdown(report["overall"]))
        else:
            lines.append(suite_markdown(report["rows"]))
        update_section(doc, key, "\n".join(lines), TITLE)
    refine_log = Path(args.refine) / "runs.jsonl"
    if (refine_log.parent / "random.json").exists():
        update_section(doc, "bench-refine", refine_section(refine_log), TITLE)
    for suite, folder in (
        ("table", args.table),
        ("random", args.random),
        ("mbm", args.mbm),
        ("refine", args.refine),
    ):
        if (Path(folder) / "runs.jsonl").exists():
            print(f"wrote {export_runs(Path(folder) / 'runs.jsonl', suite)}")
    print(f"wrote {doc}")


if __name__ == "__main__":
    main()
