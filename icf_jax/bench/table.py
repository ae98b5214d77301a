"""``icf bench table``: the paper's comparison table (Becker et al., table "comp_ppa"), reproduced.

Every method on the five scenarios (global planners on the static ones only, 0.5 s of planning as
in the paper). Deterministic methods (apf, cf) run once; stochastic ones are repeated with seeds
0, 1, ... until ``successes`` successful runs or ``max_attempts`` runs (the cap), success as a
rate. Columns as the paper's: end-effector path length [m] and duration [s] (means over the
successful runs), success, iteration time [ms] (median control-command time for reactive
methods; median planning time, marked *, for global ones). Writes ``table.md``, ``table.csv``,
``table.json`` and ``paths.png`` (end-effector paths per scenario and method) to the output folder;
the runs themselves go to ``runs.jsonl`` there (resumable).
"""

from __future__ import annotations

import csv
import functools
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write_text
from .backends import LOCAL, Backend
from .report import run_report
from .runs import Job, RunLog, known_label, run_jobs, run_method, split_label

SCENARIOS = ("static1", "static2", "dynamic1", "dynamic2", "complex")
STATIC = ("static1", "static2")
REACTIVE = ("apf", "cf", "cfp", "icf-prm", "icf-rrtstar", "icf-rrtconnect")
GLOBAL = ("prm", "rrtconnect", "rrtstar", "stomp", "chomp")
DETERMINISTIC = ("apf", "cf")
PAPER_NAMES = {
    "apf": "Khatib",
    "cf": "Ataka",
    "cfp": "CFP",
    "icf-prm": "ICF-PRM",
    "icf-rrtstar": "ICF-RRT*",
    "prm": "PRM",
    "rrtconnect": "RRTConnect",
    "rrtstar": "RRT*",
    "stomp": "STOMP",
}

# Becker et al., "Informed Circular Fields" (../shared/paper), table "comp_ppa": length [m],
# duration [s], success, iteration time [ms] (* planning time). None: "-" in the paper.
PAPER: dict[tuple[str, str], tuple[float | None, float | None, str, str]] = {
    ("static1", "prm"): (1.81, None, "100 %", "190.0*"),
    ("static1", "rrtconnect"): (1.51, None, "100 %", "74.6*"),
    ("static1", "rrtstar"): (1.71, None, "100 %", "500.0*"),
    ("static1", "stomp"): (1.34, None, "100 %", "120.1*"),
    ("static1", "apf"): (1.65, 17.81, "True", "0.020"),
    ("static1", "cf"): (1.86, 19.56, "True", "0.018"),
    ("static1", "cfp"): (1.49, 13.00, "True", "0.019"),
    ("static1", "icf-prm"): (1.41, 11.88, "100 %", "0.018"),
    ("static1", "icf-rrtstar"): (1.49, 11.78, "100 %", "0.019"),
    ("static2", "prm"): (2.02, None, "100 %", "237.3*"),
    ("static2", "rrtconnect"): (2.01, None, "100 %", "257.8*"),
    ("static2", "rrtstar"): (2.00, None, "62 %", "500.0*"),
    ("static2", "stomp"): (1.72, None, "43 %", "163.3*"),
    ("static2", "apf"): (None, None, "False", "0.039"),
    ("static2", "cf"): (None, 60.00, "False", "0.045"),
    ("static2", "cfp"): (None, None, "False", "0.209"),
    ("static2", "icf-prm"): (1.88, 30.45, "100 %", "0.057"),
    ("static2", "icf-rrtstar"): (2.15, 26.51, "100 %", "0.053"),
    ("dynamic1", "apf"): (1.50, 11.46, "True", "0.029"),
    ("dynamic1", "cf"): (1.53, 10.87, "True", "0.030"),
    ("dynamic1", "cfp"): (None, None, "False", "0.053"),
    ("dynamic1", "icf-prm"): (1.31, 12.55, "100 %", "0.035"),
    ("dynamic1", "icf-rrtstar"): (1.48, 13.13, "91 %", "0.033"),
    ("dynamic2", "apf"): (1.68, 33.81, "True", "0.020"),
    ("dynamic2", "cf"): (None, 60.00, "False", "0.021"),
    ("dynamic2", "cfp"): (1.47, 12.75, "True", "0.029"),
    ("dynamic2", "icf-prm"): (1.51, 11.96, "100 %", "0.016"),
    ("dynamic2", "icf-rrtstar"): (1.54, 12.55, "100 %", "0.014"),
    ("complex", "apf"): (None, None, "False", "0.082"),
    ("complex", "cf"): (None, None, "False", "0.080"),
    ("complex", "cfp"): (None, None, "False", "0.126"),
    ("complex", "icf-prm"): (2.12, 27.42, "71 %", "0.048"),
    ("complex", "icf-rrtstar"): (2.20, 28.46, "62 %", "0.058"),
}


def cells(
    methods: Sequence[str] = REACTIVE + GLOBAL, scenarios: Sequence[str] = SCENARIOS
) -> list[tuple[str, str]]:
    """(method, scenario) pairs of the table: global planners on static scenes only (a scene
    file, ``world.scene_files``, is static when none of its obstacles moves)."""
    from ..world.scene_files import resolve_scenario

    static = {s: s in STATIC if s in SCENARIOS else not resolve_scenario(s).is_dynamic
              for s in scenarios}  # fmt: skip
    return [
        (m, s) for s in scenarios for m in methods if split_label(m)[0] not in GLOBAL or static[s]
    ]


def _execute(
    method: str, problem: str, seed: int, budget: float, robot: str | None = None
) -> dict[str, Any]:
    from ..world.scene_files import resolve_scenario

    record = run_method(method, resolve_scenario(problem, robot=robot), seed, budget)
    record["problem"] = problem
    record["robot"] = robot
    return record


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def summarize(records: Sequence[dict[str, Any]], pairs: Sequence[tuple[str, str]]) -> list[dict]:
    """One row per (method, scenario) from its run records."""
    rows = []
    for method, scenario in pairs:
        rs = [r for r in records if r["method"] == method and r["problem"] == scenario]
        if not rs:
            continue
        ok = [r for r in rs if r["success"]]
        base = split_label(method)[0]
        is_global = base in GLOBAL
        iteration = float(np.median([r["iteration_ms_median"] for r in rs]))
        causes: dict[str, int] = {}
        for r in rs:
            causes[r["cause"]] = causes.get(r["cause"], 0) + 1
        rows.append(
            {
                "scenario": scenario,
                "method": method,
                "runs": len(rs),
                "successes": len(ok),
                "success_rate": len(ok) / len(rs),
                "deterministic": base in DETERMINISTIC,
                "length_m": float(np.mean([r["path_length"] for r in ok])) if ok else None,
                "duration_s": float(np.mean([r["duration"] for r in ok])) if ok else None,
                "iteration_ms": iteration,
                "iteration_is_planning": is_global,
                "min_clearance_m": float(min(r["min_clearance"] for r in rs)),
                "causes": causes,
                "wall_s": float(sum(r["wall_s"] for r in rs)),
                "paper": PAPER.get((scenario, base)),
            }
        )
    return rows


def _success(row: dict) -> str:
    if row["deterministic"]:
        return str(row["successes"] == row["runs"])
    return f"{100 * row['success_rate']:.0f} % ({row['successes']}/{row['runs']})"


def markdown(rows: Sequence[dict]) -> str:
    """The table with the paper's numbers beside ours."""
    lines = [
        "| scenario | method | length [m] | duration [s] | success | iteration [ms] "
        "| ends | paper: length | duration | success | iteration |",
        "|---|---|---:|---:|---|---:|---|---:|---:|---|---:|",
    ]
    for row in rows:
        star = "*" if row["iteration_is_planning"] else ""
        ends = ", ".join(f"{k} {v}" for k, v in sorted(row["causes"].items()))
        p = row["paper"]
        paper = f"{_fmt(p[0])} | {_fmt(p[1])} | {p[2]} | {p[3]}" if p else "not in the paper | | |"
        lines.append(
            f"| {row['scenario']} | {row['method']} | {_fmt(row['length_m'])} "
            f"| {_fmt(row['duration_s'])} | {_success(row)} | {row['iteration_ms']:.3f}{star} "
            f"| {ends} | {paper} |"
        )
    return "\n".join(lines)


def write_csv(rows: Sequence[dict], path: Path) -> None:
    keys = [
        "scenario", "method", "runs", "successes", "success_rate", "length_m", "duration_s",
        "iteration_ms", "iteration_is_planning", "min_clearance_m", "wall_s",
    ]  # fmt: skip
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for row in rows:
            w.writerow(["" if row[k] is None else row[k] for k in keys])


def plot_paths(records: Sequence[dict], pairs: Sequence[tuple[str, str]], path: Path) -> None:
    """End-effector paths (first successful run, else the first run) per scenario and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..world.scene_files import resolve_scenario

    scenarios = list(dict.fromkeys(s for _, s in pairs))
    fig = plt.figure(figsize=(max(6.0, 4.2 * len(scenarios)), 4.6))
    colors = plt.get_cmap("tab10")
    methods = list(dict.fromkeys(m for m, _ in pairs))
    for i, scenario in enumerate(scenarios):
        ax = fig.add_subplot(1, len(scenarios), i + 1, projection="3d")
        sc = resolve_scenario(scenario)
        for ob in sc.obstacles:
            ax.scatter(*ob.pos, s=60 * max(ob.size[0], 0.02) / 0.02, c="0.6", alpha=0.5)
        ax.scatter(*sc.goal_pos, marker="*", s=120, c="k")
        for j, method in enumerate(methods):
            rs = [r for r in records if r["method"] == method and r["problem"] == scenario]
            rs = [r for r in rs if r["success"]] or rs
            if not rs or not rs[0]["ee_path"]:
                continue
            p = np.asarray(rs[0]["ee_path"])
            style = "-" if rs[0]["success"] else ":"
            ax.plot(p[:, 0], p[:, 1], p[:, 2], style, color=colors(j % 10), label=method, lw=1.4)
        ax.set_title(scenario)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(methods), fontsize=8)
    fig.suptitle("end-effector paths (solid: success, dotted: failed run)")
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bench_table(
    out: str | Path = "out/bench-table",
    *,
    methods: Sequence[str] = REACTIVE + GLOBAL,
    scenarios: Sequence[str] = SCENARIOS,
    successes: int = 10,
    max_attempts: int = 15,
    budget: float = 0.5,
    backend: Backend = LOCAL,
    figure: bool = True,
    robot: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) the table and write its reports; returns the report dict. ``robot``: an
    embedded robot's name to pose the scenarios for (``world.retarget``; default: the Panda)."""
    for m in methods:
        if not known_label(m):
            raise ValueError(f"unknown method {m!r}; expected some of {list(REACTIVE + GLOBAL)}")
    if not 1 <= successes <= max_attempts:
        raise ValueError(
            f"need 1 <= successes <= max_attempts, got successes={successes}, "
            f"max_attempts={max_attempts}"
        )
    if robot is not None:
        from ..robot.source import robot_source

        robot_source(robot)  # an unknown name: one message before any run starts
    out = Path(out)
    log = RunLog(out / "runs.jsonl")
    others = sorted({str(r.get("robot")) for r in log.records} - {str(robot)})
    if others:
        raise ValueError(f"{out} holds runs of robot {others[0]}, not {robot}; use another --out")
    pairs = cells(methods, scenarios)
    t0 = time.perf_counter()

    def target(method: str) -> tuple[int, int]:  # (successes wanted, attempt cap)
        return (1, 1) if split_label(method)[0] in DETERMINISTIC else (successes, max_attempts)

    state: dict[tuple[str, str], list[int]] = {}  # cell -> [successes, launched]
    jobs: list[Job] = []
    for method, scenario in pairs:
        rs = [r for r in log.records if r["method"] == method and r["problem"] == scenario]
        wins, launched = sum(r["success"] for r in rs), len(rs)
        want, cap = target(method)
        more = max(0, min(want - wins, cap - launched))
        jobs += [(method, scenario, launched + k) for k in range(more)]
        state[(method, scenario)] = [wins, launched + more]

    def follow(record: dict) -> list[Job]:
        cell = (record["method"], record["problem"])
        want, cap = target(cell[0])
        s = state[cell]
        s[0] += bool(record["success"])
        if not record["success"] and s[1] < cap:  # a failure: one more attempt, up to the cap
            s[1] += 1
            return [(cell[0], cell[1], s[1] - 1)]
        return []

    run_jobs(
        jobs,
        functools.partial(_execute, budget=budget, robot=robot),
        log,
        backend=backend,
        desc="bench table",
        on_record=follow,
    )
    rows = summarize(log.records, pairs)
    command = (
        f"icf bench table --successes {successes} --max-attempts {max_attempts} "
        f"--budget {budget} {backend.describe()}" + (f" --robot {robot}" if robot else "")
    )
    report = {
        **run_report(command, t0, log.records),
        "successes_wanted": successes,
        "max_attempts": max_attempts,
        "global_budget_s": budget,
        "rows": rows,
    }
    atomic_write_text(out / "table.md", markdown(rows) + "\n")
    write_csv(rows, out / "table.csv")
    atomic_write_text(out / "table.json", json.dumps(report, indent=1) + "\n")
    if figure:
        plot_paths(log.records, pairs, out / "paths.png")
    return report
