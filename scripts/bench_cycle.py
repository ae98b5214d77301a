"""Benchmark: the whole agent cycle of CFP or ICF, the planner's public ``update`` (evaluation,
selection, agents made on encounters; ICF also its plan followers and plan requests), from the
start state of a named scenario, the planner made as ``icf run`` makes it (``make_planner``,
lockstep: ICF's global plans block).

After ``--warm`` cycles (compilation), ``--cycles`` cycles are timed; the agent creation on
encounters is timed apart. The run's decisions are printed (agents created, evicted, the last
selected one), so two versions can be compared for the same behaviour. To compare with earlier
code, run it with ``PYTHONPATH`` pointing at that tree: the script uses only public classes.

    python scripts/bench_cycle.py [--method cfp | icf-prm | icf-rrtconnect ...]
        [--scenario static1] [--cycles 30] [--warm 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import icf_jax as ij
from icf_jax.agents.rollout import initial_state
from icf_jax.bench.report import device_description
from icf_jax.planners.cfp import CFPPlanner
from icf_jax.planners.icf import ICFPlanner
from icf_jax.planners.registry import make_planner
from icf_jax.runtime import configure_low_latency
from icf_jax.world.scene import build_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--method", default="cfp", help="an agent method: cfp or icf-PLANNER")
    parser.add_argument("--scenario", default="static1")
    parser.add_argument("--cycles", type=int, default=30)
    parser.add_argument("--warm", type=int, default=3)
    args = parser.parse_args()
    configure_low_latency()
    sc = ij.load_scenario(args.scenario)
    world = build_world(sc)
    planner = make_planner(args.method, world, sc, seed=0)
    if not isinstance(planner, CFPPlanner | ICFPlanner):
        raise SystemExit(f"{args.method} has no agent cycle; use cfp or an icf-* method")
    state = initial_state(world.model, sc.q_start)
    t0 = time.perf_counter()
    planner.start(state)
    for i in range(args.warm):
        planner.update(state.replace(t=state.t + planner.period * (i + 1)))
    first = time.perf_counter() - t0
    spawn_times: list[float] = []
    spawn = planner.spawner.spawn

    def timed_spawn(*a):
        t = time.perf_counter()
        out = spawn(*a)
        spawn_times.append(time.perf_counter() - t)
        return out

    planner.spawner.spawn = timed_spawn  # type: ignore[method-assign]
    times = []
    decision = None
    for i in range(args.cycles):
        t = time.perf_counter()
        decision = planner.update(state.replace(t=state.t + planner.period * (args.warm + i + 1)))
        times.append(time.perf_counter() - t)
    assert decision is not None
    pool = planner.pool
    print(f"device: {device_description()}")
    planner.close()
    print(
        f"{args.method} {args.scenario}: start + {args.warm} cycles (compilation) {first:.1f} s; "
        f"cycle median {1e3 * np.median(times):.1f} ms (p90 {1e3 * np.percentile(times, 90):.1f}), "
        f"agents made on encounters {1e3 * np.median(spawn_times):.1f} ms; created {pool.created}, "
        f"evicted {pool.evicted}, selected {decision.info.get('best_label')}"
    )


if __name__ == "__main__":
    main()
