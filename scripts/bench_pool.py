"""Benchmark: one agent cycle, ``AgentPool.evaluate`` (what CFP and ICF call every 0.1 s).

A pool of ``--agents`` cf-fixed agents (random field vectors) on a named scenario is evaluated
``--cycles`` times from the start state; the first call (compilation) is reported apart from the
median of the others. To compare with earlier code, run it with ``PYTHONPATH`` pointing at that
tree and ``--no-write``: the script uses only the pool's public API.

    python scripts/bench_pool.py [--scenario static1] [--agents 12] [--cycles 40] [--no-write]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import icf_jax as ij
from icf_jax.agents.pool import Agent, AgentPool, PoolConfig
from icf_jax.agents.rollout import initial_state
from icf_jax.bench.report import device_description, today, update_section
from icf_jax.control import make_params
from icf_jax.runtime import configure_low_latency
from icf_jax.world.scene import build_world

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="static1-compact")
    parser.add_argument("--agents", type=int, default=12)
    parser.add_argument("--cycles", type=int, default=40)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    configure_low_latency()
    sc = ij.load_scenario(args.scenario)
    world = build_world(sc)
    cfg = PoolConfig(capacity=args.agents)
    pool = AgentPool(world, cfg)
    base = make_params(world.model, world.obstacles.capacity, "cf-fixed", dt=cfg.agent_dt)
    rng = np.random.default_rng(0)
    for i in range(args.agents):
        f = rng.normal(size=base.field.shape)
        f /= np.linalg.norm(f, axis=-1, keepdims=True)
        pool.add(Agent(base.replace(field=jnp.asarray(f, base.field.dtype)), f"a{i}"))
    state = initial_state(world.model, sc.q_start)
    t0 = time.perf_counter()
    pool.evaluate(state)
    first = time.perf_counter() - t0
    times = []
    for _ in range(args.cycles):
        t0 = time.perf_counter()
        pool.evaluate(state)
        times.append(time.perf_counter() - t0)
    ms = 1e3 * np.asarray(times)
    print(f"device: {device_description()}")
    print(
        f"{args.scenario}, {args.agents} agents x {cfg.horizon} steps: first call {first:.1f} s, "
        f"cycle median {np.median(ms):.1f} ms, p90 {np.percentile(ms, 90):.1f} ms"
    )
    if not args.no_write:
        body = (
            f"`python scripts/bench_pool.py --scenario {args.scenario} --agents {args.agents} "
            f"--cycles {args.cycles}` — {device_description()}; {today()}.\n\n"
            f"| scenario | agents x steps | first call (compile) [s] | cycle median [ms] "
            f"| p90 [ms] |\n|---|---|---:|---:|---:|\n"
            f"| {args.scenario} | {args.agents} x {cfg.horizon} | {first:.1f} "
            f"| {np.median(ms):.1f} | {np.percentile(ms, 90):.1f} |"
        )
        update_section(DOCS, "pool-cycle", body, "Benchmarks")


if __name__ == "__main__":
    main()
