"""Benchmark: public pure functions called eagerly (a notebook cell, a host loop), not inside a
user's own ``jax.jit``.

Each function is called once with an empty compilation cache (its first call: tracing and
compiling) and then ``--repeats`` times (the median call). To compare with earlier code, run it
with ``PYTHONPATH`` pointing at that tree and ``--no-write``: the script uses only public
functions.

    python scripts/bench_eager.py [--repeats 20] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

# an empty cache folder, set before JAX starts: the first calls compile
os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="icf-eager-")

import jax  # noqa: E402
import numpy as np  # noqa: E402

import icf_jax as ij  # noqa: E402
from icf_jax.agents.batch import predict  # noqa: E402
from icf_jax.agents.cost import default_cost_weights, trajectory_cost  # noqa: E402
from icf_jax.agents.rollout import initial_state  # noqa: E402
from icf_jax.bench.report import device_description, today, update_section  # noqa: E402
from icf_jax.control import make_params  # noqa: E402
from icf_jax.robot.kinematics import forward_kinematics, jacobians  # noqa: E402
from icf_jax.world.scene import build_world  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def timed(f, repeats: int) -> tuple[float, float]:
    """(first call, median of the next ``repeats``) in seconds."""
    t0 = time.perf_counter()
    jax.block_until_ready(f())
    first = time.perf_counter() - t0
    calls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        calls.append(time.perf_counter() - t0)
    return first, statistics.median(calls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    print(f"device: {device_description()}")
    model = ij.panda()
    q = np.asarray(ij.PANDA_HOME, np.float32)
    sc = ij.load_scenario("static1-compact")
    world = build_world(sc)
    params = make_params(world.model, world.obstacles.capacity, "cf-fixed", dt=0.05)
    state = initial_state(world.model, sc.q_start)
    _, trace = jax.jit(predict, static_argnums=3)(params, state, world, 40)
    weights = default_cost_weights()
    rows = {
        "`forward_kinematics(model, q)`": lambda: forward_kinematics(model, q),
        "`jacobians(model, kin)`": lambda: jacobians(model, forward_kinematics(model, q)),
        "`trajectory_cost(trace, world, w)` (40 steps)": lambda: trajectory_cost(
            trace, world, weights
        ),
    }
    lines = ["| call | first call [ms] | then, median [ms] |", "|---|---:|---:|"]
    for name, f in rows.items():
        first, median = timed(f, args.repeats)
        lines.append(f"| {name} | {first * 1e3:.0f} | {median * 1e3:.2f} |")
        print(lines[-1])
    if not args.no_write:
        body = (
            f"`python scripts/bench_eager.py --repeats {args.repeats}` — "
            f"{device_description()}; {today()}; empty compilation cache.\n\n" + "\n".join(lines)
        )
        update_section(DOCS, "eager-calls", body, "Benchmarks")


if __name__ == "__main__":
    main()
