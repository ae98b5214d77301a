"""Benchmark: global pre-planning — validity checks per second and planning time per planner,
with the compiled checker (``global_planning/native.py``) and the MuJoCo path before it in the
same run, on our scenes and the shared MotionBenchMaker problems; and the time of one
field-vector extraction (Algorithms 1 and 2) for 5 control points x obstacles.

    python scripts/bench_global.py [--repeats 3] [--budget 0.5] [--mbm-first 20]

Planning goes through the public ``plan(PlanRequest(...))`` (what the ICF planners' worker and
``icf bench mbm`` call: solve, then 0.05 s of simplification at most). Writes
docs/benchmarks.md (section ``global``).
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Iterator
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import icf_jax as ij
from icf_jax.bench.report import device_description, today, update_section
from icf_jax.global_planning import native, ompl_plan
from icf_jax.global_planning.extraction import extract_field_vectors
from icf_jax.global_planning.ompl_plan import PLANNERS, PlanRequest, plan
from icf_jax.global_planning.validity import SphereValidity
from icf_jax.world.cloud import cloud_at
from icf_jax.world.scene import build_world

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
SCENES = ("static1-compact", "static2-compact", "complex-compact")
PLAN_SCENES = (*SCENES, "static2")  # the paper-scale static2: its 4 cm wall needs the resolution
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "mbm" / "problems"
FAMILIES = ("bookshelf_small_panda", "box_panda", "table_pick_panda")
CHECKERS = ("mujoco", "compiled")


@contextlib.contextmanager
def checker(kind: str) -> Iterator[None]:
    """Plans and checkers made inside use the compiled checker or, as before it, MuJoCo's
    pipeline per state (the library's no-compiler path)."""
    saved = list(native._LIB)
    native.library()
    if kind == "mujoco":
        native._LIB[:] = [None]
    ompl_plan._CHECKERS.clear()
    try:
        yield
    finally:
        native._LIB[:] = saved
        ompl_plan._CHECKERS.clear()


def check_rates(robot, obstacles, n: int = 20000) -> tuple[float, float, float]:
    """Checks/s: MuJoCo's pipeline from Python, the compiled check from Python, and the
    compiled check in one batched call (the kernel alone), on uniform random states."""
    v = SphereValidity(robot, obstacles, 0.005)
    assert v.native is not None, "no compiled checker (no C compiler?)"
    lo, hi = v.mj.jnt_range[: v.mj.nq].T
    qs = np.random.default_rng(0).uniform(lo, hi, (n, v.mj.nq))
    rates = []
    for fn in (v.valid_mujoco, v.native.valid):
        t0 = time.perf_counter()
        for q in qs[: n // 4]:
            fn(q)
        rates.append((n // 4) / (time.perf_counter() - t0))
    t0 = time.perf_counter()
    v.native.valid_batch(qs)
    rates.append(n / (time.perf_counter() - t0))
    return rates[0], rates[1], rates[2]


def mbm_problems(first: int) -> list:
    from icf_jax.bench.suite import _mbm_scenario
    from icf_jax.world.mbm import default_mbm_urdf

    if not SHARED.is_dir():
        print(f"no MotionBenchMaker problems at {SHARED}: skipped")
        return []
    urdf = str(default_mbm_urdf(SHARED))
    return [
        _mbm_scenario(str(SHARED), f"{fam}/scene{i:04d}", urdf)
        for fam in FAMILIES
        for i in range(1, first + 1)
    ]


def request(sc, planner: str, budget: float) -> PlanRequest:
    return PlanRequest(
        sc.robot,
        tuple(sc.obstacles),
        tuple(float(x) for x in sc.q_start),
        tuple(float(x) for x in sc.q_goal),
        planner,
        budget,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--budget", type=float, default=0.5)
    parser.add_argument("--mbm-first", type=int, default=20, help="problems per MBM family")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    device = device_description()
    print(f"device: {device}")
    problems = mbm_problems(args.mbm_first)
    lines = [
        "Validity checks per second (collision spheres against the scene's primitives, margin "
        "5 mm, uniform random states):",
        "",
        "| scene | obstacles | MuJoCo pipeline, per call [1/s] | compiled, per call [1/s] "
        "| compiled, batched (kernel) [1/s] |",
        "|---|---:|---:|---:|---:|",
    ]
    rate_scenes = [(name, ij.load_scenario(name)) for name in SCENES]
    rate_scenes += [(p.name, p) for p in problems[:: args.mbm_first]]  # each family's first
    for name, sc in rate_scenes:
        a, b, c = check_rates(sc.robot, sc.obstacles)
        lines.append(f"| {name} | {len(sc.obstacles)} | {a:,.0f} | {b:,.0f} | {c:,.0f} |")
        print(lines[-1])
    lines += [
        "",
        f"Planning time on our scenes ({args.repeats} plans each, budget {args.budget} s, "
        "margin 5 mm, resolution 0.002; RRT* always uses its whole budget), both checkers in "
        "the same run:",
        "",
        "| scene | planner | checker | solved | median time [s] | max time [s] | median checks/s |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for name in PLAN_SCENES:
        sc = ij.load_scenario(name)
        for planner in PLANNERS:
            for kind in CHECKERS:
                with checker(kind):
                    res = [plan(request(sc, planner, args.budget)) for _ in range(args.repeats)]
                times = [r.planning_time for r in res]
                rate = np.median([r.checks_per_s for r in res])
                ok = sum(r.solved for r in res)
                lines.append(
                    f"| {name} | {planner} | {kind} | {ok}/{len(res)} "
                    f"| {np.median(times):.4f} | {max(times):.4f} | {rate:,.0f} |"
                )
                print(lines[-1])
    if problems:
        lines += [
            "",
            f"MotionBenchMaker: the first {args.mbm_first} problems of each of the three shared "
            f"families ({len(problems)} problems, one plan each, budget {args.budget} s as in "
            "`icf bench mbm`), both checkers in the same run; times are solve + simplification "
            "(at most 0.05 s), as the planners receive them:",
            "",
            "| planner | checker | solved | median time [ms] | p90 time [ms] "
            "| median checks | median checks/s |",
            "|---|---|---:|---:|---:|---:|---:|",
        ]
        for planner in PLANNERS:
            for kind in CHECKERS:
                with checker(kind):
                    res = [plan(request(sc, planner, args.budget)) for sc in problems]
                solved = [r for r in res if r.solved]
                ms = np.array([r.planning_time for r in solved]) * 1e3
                med, p90 = (
                    (f"{np.median(ms):.1f}", f"{np.percentile(ms, 90):.1f}")
                    if len(ms)
                    else ("-", "-")
                )
                lines.append(
                    f"| {planner} | {kind} | {len(solved)}/{len(res)} | {med} | {p90} "
                    f"| {np.median([r.checks for r in res]):,.0f} "
                    f"| {np.median([r.checks_per_s for r in res]):,.0f} |"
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
            f"`python scripts/bench_global.py --repeats {args.repeats} --budget {args.budget} "
            f"--mbm-first {args.mbm_first}`. "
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
