"""Benchmark: compile time of the programs a user (and the test suite) waits for.

The suite and a scene's first run are mostly XLA compilation on a small CPU, so this is timed
like run time: each program lowered and compiled from an empty cache (the persistent
compilation cache off), its trace-and-lower and compile times apart, with the size of its
optimised HLO (lines, fusions) — the size is what grows when autodiff through unrolled code
is copied into consumers. Writes docs/benchmarks.md.

    python scripts/bench_compile.py [--repeats 2] [--no-write]

Programs: the real robot's command (``Controller``'s jitted call, 1,000 moving points), an
agent batch (``predict_batch``, 64 agents x 1,000 points x 100 steps) and a gradient refinement
(``refine``, static1, 3 Adam steps over a horizon of 8).
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from bench_agents import agents, world_with_points
from bench_control import scene_cloud

import icf_jax as ij
from icf_jax.agents.batch import predict_batch, snapshot_world
from icf_jax.agents.cost import default_cost_weights
from icf_jax.agents.refine import refine
from icf_jax.agents.rollout import initial_state
from icf_jax.bench.report import device_description, today, update_section
from icf_jax.control import make_params
from icf_jax.planners.reactive import Controller
from icf_jax.runtime import set_xla_flags
from icf_jax.world.scene import build_world

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def programs() -> dict:
    """name -> (jitted function, its arguments)."""
    model = ij.panda()
    goal_rot = np.diag([1.0, -1.0, -1.0])
    ctrl = Controller(
        model, make_params(model, 2, "cf-fixed"), np.array([0.45, -0.3, 0.35]), goal_rot
    )
    q = np.asarray(ij.PANDA_HOME + 0.1, np.float32)
    dq = np.linspace(-0.3, 0.3, 7).astype(np.float32)
    ctrl._check_cloud(scene_cloud(1000))  # the cloud the public call would pass on
    command = (ctrl._fn, ctrl._call_args(ctrl._joints(q, dq)))

    world = snapshot_world(world_with_points(1000), jnp.float32(0.0))
    params, states = agents(world, 64)
    batch = (jax.jit(predict_batch, static_argnums=3), (params, states, world, 100))

    sc = ij.load_scenario("static1-compact")
    scene = build_world(sc, spacing=0.1)
    base = make_params(scene.model, scene.obstacles.capacity, "cf-fixed", dt=0.05)
    start = initial_state(scene.model, sc.q_start)
    grad = (refine, (base, start, scene, default_cost_weights(), optax.adam(0.01), 3, 8))
    return {"Controller.command": command, "predict_batch 64 x 1000": batch, "refine": grad}


def measure(fn, args) -> tuple[float, float, int, int]:
    """(trace and lower [s], compile [s], optimised HLO lines, fusions), with jit's caches
    cleared first."""
    jax.clear_caches()
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    t1 = time.perf_counter()
    text = lowered.compile().as_text()
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, text.count("\n"), len(re.findall(r" fusion\(", text))


def main() -> None:
    set_xla_flags()
    jax.config.update("jax_enable_compilation_cache", False)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    device = device_description()
    print(f"device: {device}")
    rows = []
    for name, (fn, inputs) in programs().items():
        runs = [measure(fn, inputs) for _ in range(args.repeats)]
        lower = min(r[0] for r in runs)
        comp = min(r[1] for r in runs)
        lines, fusions = runs[0][2], runs[0][3]
        print(f"{name}: trace+lower {lower:.1f} s, compile {comp:.1f} s, {lines} HLO lines")
        rows.append(f"| {name} | {lower:.1f} | {comp:.1f} | {lines:,} | {fusions:,} |")
    if args.no_write:
        return
    body = "\n".join(
        [
            "### Compile time on CPU",
            "",
            "Each program traced, lowered and compiled with jit's caches cleared and the "
            f"persistent cache off, best of {args.repeats} (`python scripts/bench_compile.py`).",
            f"Device: {device}. Date: {today()}.",
            "",
            "| program | trace and lower [s] | compile [s] | optimised HLO lines | fusions |",
            "|---|---:|---:|---:|---:|",
            *rows,
        ]
    )
    update_section(DOCS, "compile-cpu", body, "Benchmarks")
    print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()
