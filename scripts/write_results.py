"""Copy the benchmark reports from their output folders into docs/results.md.

    python scripts/write_results.py [--table out/bench-table] [--random out/bench-random] \
        [--mbm out/bench-mbm]

Each suite's section (``<!-- bench-SUITE:begin -->`` ... ``end``) is replaced by its report: the
command that made it, machine, date and wall time, then the tables; the table's path figure goes to
docs/img/bench_paths.png. Sections of suites whose folder has no report are left as they are.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--table", default="out/bench-table")
    parser.add_argument("--random", default="out/bench-random")
    parser.add_argument("--mbm", default="out/bench-mbm")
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
    print(f"wrote {doc}")


if __name__ == "__main__":
    main()
