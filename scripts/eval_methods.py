"""Run methods on scenarios over several seeds; success counts, causes and metrics to docs.

Each run is simulated in lockstep mode and judged by MuJoCo; its summary is appended to a JSON
lines file (``--log``), so an interrupted evaluation resumes where it stopped. The table (one
row per method and scenario) goes to docs/methods.md, section ``--section``.

    python scripts/eval_methods.py --methods cfp --scenarios static1 static2 dynamic1 dynamic2 \
        complex --seeds 1 --section cfp
    python scripts/eval_methods.py --methods icf-prm icf-rrtstar --scenarios static2 complex \
        --seeds 10 --section icf
    python scripts/eval_methods.py --methods prm rrtconnect rrtstar --scenarios static1 static2 \
        --seeds 3 --section global
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from icf_jax.bench.report import device_description, today, update_section
from icf_jax.runtime import configure_low_latency

DOCS = Path(__file__).resolve().parents[1] / "docs" / "methods.md"


def run_one(method: str, scenario_name: str, seed: int, budget: float) -> dict:
    from icf_jax.planners.registry import GLOBAL_METHODS, make_planner
    from icf_jax.sim.open_loop import simulate_global
    from icf_jax.sim.simulate import simulate
    from icf_jax.world.scenarios import load_scenario
    from icf_jax.world.scene import build_world

    scenario = load_scenario(scenario_name)
    t0 = time.perf_counter()
    if method in GLOBAL_METHODS:
        result = simulate_global(scenario, method, time_budget=budget)
    else:
        world = build_world(scenario)
        planner = make_planner(method, world, scenario, seed=seed)
        result = simulate(scenario, planner=planner, world=world)
    out = result.summary()
    out.update(seed=seed, wall_s=time.perf_counter() - t0)
    return out


def table(rows: list[dict]) -> list[str]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["method"], r["scenario"]), []).append(r)
    lines = [
        "| method | scenario | success | ends | length [m] | duration [s] | min clearance [m] "
        "| iteration [ms] |",
        "|---|---|---:|---|---:|---:|---:|---:|",
    ]
    for (method, scenario), rs in sorted(groups.items()):
        ok = [r for r in rs if r["success"]]
        ends = ", ".join(f"{k} {v}" for k, v in sorted(Counter(r["reason"] for r in rs).items()))

        def mean(key, rs=ok):
            return f"{np.mean([r[key] for r in rs]):.2f}" if rs else "-"

        it = np.median([r["iteration_ms_median"] for r in rs])
        star = "*" if rs[0]["mode"] == "open-loop" else ""
        clear = f"{min(r['min_clearance'] for r in rs):.3f}"
        lines.append(
            f"| {method} | {scenario} | {len(ok)}/{len(rs)} | {ends} | {mean('path_length')} "
            f"| {mean('duration')} | {clear} | {it:.3f}{star} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", nargs="+", required=True)
    parser.add_argument("--scenarios", nargs="+", required=True)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--budget", type=float, default=5.0, help="global planners alone [s]")
    parser.add_argument("--section", required=True, help="section name in docs/methods.md")
    parser.add_argument("--log", help="JSON lines file (default: out/eval-SECTION.jsonl)")
    parser.add_argument(
        "--report", action="store_true", help="only write the table of the runs in the log"
    )
    args = parser.parse_args()
    configure_low_latency()
    log = Path(args.log or f"out/eval-{args.section}.jsonl")
    log.parent.mkdir(parents=True, exist_ok=True)
    done = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    have = {(r["method"], r["scenario"], r["seed"]) for r in done}
    jobs = [
        (m, s, k)
        for m in args.methods
        for s in args.scenarios
        for k in range(args.seeds)
        if (m, s, k) not in have and not args.report
    ]
    device = device_description()
    print(f"device: {device}; {len(jobs)} runs to do, {len(have)} already in {log}")
    for method, scenario, seed in tqdm(jobs, unit="run"):
        row = run_one(method, scenario, seed, args.budget)
        done.append(row)
        with log.open("a") as f:
            f.write(json.dumps(row) + "\n")
        tqdm.write(
            f"{method} {scenario} seed {seed}: {row['reason']} in {row['duration']:.1f} s "
            f"(wall {row['wall_s']:.0f} s)"
        )
    rows = [r for r in done if r["method"] in args.methods and r["scenario"] in args.scenarios]
    wall = sum(r["wall_s"] for r in rows)
    body = "\n".join(
        [
            f"### {args.section}",
            "",
            f"`python scripts/eval_methods.py --methods {' '.join(args.methods)} --scenarios "
            f"{' '.join(args.scenarios)} --seeds {args.seeds} --budget {args.budget} "
            f"--section {args.section}`; "
            f"{len(rows)} runs done, lockstep mode, judged by MuJoCo; {wall / 60:.0f} min of wall "
            "time.",
            f"Device: {device}. Date: {today()}. Lengths and durations are means over the "
            "successful runs; min clearance is over all runs; iteration = median control-command "
            "time (* = planning time of a global planner alone).",
            "",
            *table(rows),
        ]
    )
    print(body)
    update_section(DOCS, args.section, body, "Methods on the scenarios")


if __name__ == "__main__":
    main()
