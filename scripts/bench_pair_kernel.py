"""Benchmark: the rigid force path's GPU pair kernel (``fields.pair_kernel``) against the XLA
loop it replaces, in one process, on ``bench_agents.py``'s world (a box and a ball, 1,000
points).

For each path: compile time, agent-steps/s of ``predict_batch`` (best of 5 runs, alternating
rounds), the device kernels per step from a profile, and how far the two predictions drift
apart (joint positions; each agent's collision outcome). Writes docs/benchmarks.md.

    python scripts/bench_pair_kernel.py [--agents 4096] [--steps 200] [--rounds 2]

On a CPU both paths are the XLA loop (the kernel is the GPU's): the run only checks the script.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from bench_agents import agents, world_with_points

from icf_jax.agents.batch import predict_batch, snapshot_world
from icf_jax.bench.report import device_description, today, update_section
from icf_jax.fields import pair_kernel
from icf_jax.runtime import set_xla_flags

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
PATHS = ("xla", "kernel")


def compiled(path: str, params, states, world, steps: int):
    """predict_batch compiled with the given pair loop (a fresh trace: jit caches are cleared)."""
    jax.clear_caches()
    supported = pair_kernel.supported
    if path == "xla":
        pair_kernel.supported = lambda block: False  # type: ignore[assignment]
    try:
        fn = jax.jit(lambda p, s, w: predict_batch(p, s, w, steps))
        t0 = time.perf_counter()
        program = fn.lower(params, states, world).compile()
        return program, time.perf_counter() - t0
    finally:
        pair_kernel.supported = supported  # type: ignore[assignment]


def kernels_per_step(program, args, steps: int) -> tuple[float, int, list[tuple[str, float]]]:
    """Device time [us] and kernel launches per step, and the four longest kernels."""
    jax.block_until_ready(program(*args))
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        jax.block_until_ready(program(*args))
        jax.profiler.stop_trace()
        found = sorted(glob.glob(f"{tmp}/plugins/profile/*/*.trace.json.gz"))
        trace = json.load(gzip.open(found[-1]))
    events = trace["traceEvents"]
    names = {e["pid"]: e["args"]["name"] for e in events if e.get("name") == "process_name"}
    total: collections.Counter[str] = collections.Counter()
    count = 0
    for e in events:
        if e.get("ph") == "X" and "/device:" in names.get(e["pid"], ""):
            total[e["name"]] += e["dur"]
            count += 1
    top = [(n, t / steps) for n, t in total.most_common(4)]
    return sum(total.values()) / steps, round(count / steps), top


def main() -> None:
    set_xla_flags()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    device = device_description()
    print(f"device: {device}")
    if jax.default_backend() != "gpu":
        print("no GPU: both paths are the XLA loop here (the run checks the script only)")
    world = snapshot_world(world_with_points(1000), jnp.float32(0.0))
    params, states = agents(world, args.agents)
    inputs = (params, states, world)
    programs, compile_s, traces, profiles = {}, {}, {}, {}
    for path in PATHS:
        programs[path], compile_s[path] = compiled(path, *inputs, args.steps)
        traces[path] = jax.block_until_ready(programs[path](*inputs))[1]
        profiles[path] = kernels_per_step(programs[path], inputs, args.steps)
        print(f"{path}: compile {compile_s[path]:.1f} s; {profiles[path][0]:.1f} us/step")
    best = {path: np.inf for path in PATHS}
    for r in range(args.rounds):
        for path in PATHS:
            for _ in range(5):
                t0 = time.perf_counter()
                jax.block_until_ready(programs[path](*inputs))
                best[path] = min(best[path], time.perf_counter() - t0)
            rate = args.agents * args.steps / best[path]
            print(f"round {r} {path}: {best[path] * 1e3:.2f} ms, {rate:.4g} agent-steps/s")
    qa, qb = (np.asarray(traces[p].q) for p in PATHS)
    drift = np.abs(qa - qb).max(axis=(1, 2))
    hit = [np.asarray(traces[p].clearance).min(axis=1) < 0.0 for p in PATHS]
    same = float(np.mean(hit[0] == hit[1]))
    print(
        f"drift: max |q_xla - q_kernel| per agent median {np.median(drift):.1e} rad, max "
        f"{drift.max():.1e}; same collision outcome for {same:.2%} of the agents"
    )
    if not args.no_write:
        write(args, device, compile_s, best, profiles, drift, same)


def write(args, device, compile_s, best, profiles, drift, same) -> None:
    lines = [
        "| pair loop | compile [s] | run [ms] | agent-steps/s | device us/step | kernels/step "
        "| longest kernels [us/step] |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for path in PATHS:
        us, count, top = profiles[path]
        longest = ", ".join(f"{n[:32]} {t:.1f}" for n, t in top)
        lines.append(
            f"| {path} | {compile_s[path]:.1f} | {best[path] * 1e3:.2f} | "
            f"{args.agents * args.steps / best[path]:,.0f} | {us:.1f} | {count} | {longest} |"
        )
    body = "\n".join(
        [
            f"### The GPU pair kernel against the XLA loop, {jax.default_backend().upper()}",
            "",
            f"`predict_batch`, {args.agents} agents x {args.steps} steps, 1,000 points "
            f"(`python scripts/bench_pair_kernel.py --agents {args.agents} --steps "
            f"{args.steps}`), one process, best of {5 * args.rounds} runs per path.",
            f"Device: {device}. Date: {today()}.",
            "",
            *lines,
            "",
            f"Drift of the predictions: max |q_xla - q_kernel| per agent, median "
            f"{np.median(drift):.1e} rad, max {drift.max():.1e}; the same collision outcome for "
            f"{same:.2%} of the agents.",
        ]
    )
    update_section(DOCS, f"pair-kernel-{jax.default_backend()}", body, "Benchmarks")


if __name__ == "__main__":
    main()
