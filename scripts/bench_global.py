"""Benchmark: global pre-planning — validity checks per second, planning time per planner, and
the time of one field-vector extraction (Algorithms 1 and 2) for 5 control points x obstacles.

    python scripts/bench_global.py [--repeats 5] [--budget 2.0]

Writes docs/benchmarks.md (section ``global``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import icf_jax as ij
from icf_jax.bench.report import device_description, today, update_section
from icf_jax.global_planning.extraction import extract_field_vectors
from icf_jax.global_planning.ompl_plan import PLANNERS, RESOLUTION, PlanRequest, plan
from icf_jax.global_planning.validity import SphereValidity
from icf_jax.world.cloud import cloud_at
from icf_jax.world.scene import build_world

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
SCENES = ("static1-compact", "static2-compact", "complex-compact")
PLAN_SCENES = (*SCENES, "static2")  # the paper-scale static2: its 4 cm wall needs the resolution
PREVIOUS_RESOLUTION = 0.01  # OMPL's default, used until 2026-12-15


def checks_per_second(sc, n: int = 20000) -> tuple[float, float]:
    checker = SphereValidity(sc.robot, sc.obstacles, 0.005)
    model = sc.robot.model()
    qs = np.random.default_rng(0).uniform(
        np.asarray(model.q_lower), np.asarray(model.q_upper), (n, 7)
    )
    t0 = time.perf_counter()
    for q in qs:
        checker.valid(q)
    valid_rate = n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    checker.clearance_batch(qs[:2000])
    batch_rate = 2000 / (time.perf_counter() - t0)
    return valid_rate, batch_rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--budget", type=float, default=2.0)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    device = device_description()
    print(f"device: {device}")
    lines = [
        "Validity checks per second (collision spheres against the scene's primitives):",
        "",
        "| scene | obstacles | `valid` (MuJoCo collision pipeline) [1/s] "
        "| `clearance_batch` (NumPy SDF) [1/s] |",
        "|---|---:|---:|---:|",
    ]
    for name in SCENES:
        sc = ij.load_scenario(name)
        v, b = checks_per_second(sc)
        lines.append(f"| {name} | {len(sc.obstacles)} | {v:,.0f} | {b:,.0f} |")
        print(lines[-1])
    lines += [
        "",
        f"Planning time from start to goal configuration ({args.repeats} plans each, budget "
        f"{args.budget} s, margin 5 mm; RRT* always uses its whole budget), at the validity "
        f"resolution used until 2026-12-15 ({PREVIOUS_RESOLUTION}) and the current one "
        f"({RESOLUTION}), in the same run:",
        "",
        "| scene | planner | resolution | solved | median time [s] | max time [s] "
        "| median checks/s |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for name in PLAN_SCENES:
        sc = ij.load_scenario(name)
        for planner in PLANNERS:
            for resolution in (PREVIOUS_RESOLUTION, RESOLUTION):
                request = PlanRequest(
                    sc.robot,
                    tuple(sc.obstacles),
                    tuple(sc.q_start),
                    tuple(sc.q_goal),
                    planner,
                    args.budget,
                    resolution,
                )
                res = [plan(request) for _ in range(args.repeats)]
                times = [r.planning_time for r in res]
                rate = np.median([r.checks_per_s for r in res])
                ok = sum(r.solved for r in res)
                lines.append(
                    f"| {name} | {planner} | {resolution} | {ok}/{len(res)} "
                    f"| {np.median(times):.3f} | {max(times):.3f} | {rate:,.0f} |"
                )
                print(lines[-1])
    lines += [
        "",
        "One extraction (batched FK of a 32-state joint path, Algorithms 1 and 2 for the end "
        "effector and 4 body control points x every obstacle, against the scene's cloud at "
        "0.05 m spacing), jitted:",
        "",
        "| scene | obstacles | cloud points | compile [s] | run [ms] |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in SCENES:
        sc = ij.load_scenario(name)
        world = build_world(sc, 0.05)
        cloud = cloud_at(world.template, world.obstacles, 0.0)
        path = jnp.asarray(np.linspace(sc.q_start, sc.q_goal, 32), dtype=world.model.dtype)
        n_obs = world.obstacles.capacity
        fn = jax.jit(extract_field_vectors, static_argnums=3)
        t0 = time.perf_counter()
        jax.block_until_ready(fn(world.model, cloud, path, n_obs, 0.2))
        compile_s = time.perf_counter() - t0
        reps = 50
        t0 = time.perf_counter()
        for _ in range(reps):
            out = fn(world.model, cloud, path, n_obs, 0.2)
        jax.block_until_ready(out)
        run_ms = (time.perf_counter() - t0) / reps * 1e3
        pts = int(world.template.valid.sum())
        lines.append(f"| {name} | {n_obs} | {pts} | {compile_s:.2f} | {run_ms:.2f} |")
        print(lines[-1])
    body = "\n".join(
        [
            "### Global pre-planning",
            "",
            f"`python scripts/bench_global.py --repeats {args.repeats} --budget {args.budget}`. "
            f"Device: {device}. Date: {today()}.",
            "",
            *lines,
        ]
    )
    print(body)
    if not args.no_write:
        update_section(DOCS, "global", body, "Benchmarks")


if __name__ == "__main__":
    main()
