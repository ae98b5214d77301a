"""Profile: where a batch of predictive agents spends its time, kernel by kernel.

Rolls out ``predict_batch`` (``cf-fixed`` agents with random field vectors, the trace the cost
needs) on the bookshelf of ``bench_control.py`` seen as raw points, voxel-downsampled and
range-culled as ``bench_agents.py --shelf`` does, with the XLA flags ``icf run`` uses (every
core kept, as in ``bench_agents.py``). One warm call is traced with the JAX profiler; its XLA
kernels are summed by name (one kernel runs once per loop step) and listed with their share
of the device time, output shape and the JAX operation they come from. XLA's cost analysis of
the compiled program gives flops and bytes per agent-step, and with the measured time the
rates reached. Writes a section of docs/benchmarks.md per device platform (``--no-write``:
print only).

    python scripts/profile_agents.py [--agents 64] [--points 10000] [--steps 100] [--top 12]
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from icf_jax.runtime import set_xla_flags

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def kernel_table(hlo: str) -> dict[str, tuple[str, str]]:
    """Per top-level instruction of the compiled HLO text: (output shape, the last part of the
    JAX operation name in its metadata)."""
    out = {}
    for line in hlo.splitlines():
        m = re.match(r"\s+(?:ROOT )?%([\w.\-]+) = \(?([a-z0-9]+\[[0-9,]*\])", line)
        if m is None or m.group(1) in out:
            continue
        op = re.search(r'op_name="([^"]*)"', line)
        out[m.group(1)] = (m.group(2), op.group(1).split("/")[-1] if op else "")
    return out


CONTAINERS = ("while", "conditional", "call")  # their time is their kernels' time


def profile(fn, args, trace_dir: str) -> dict[tuple[str, str], float]:
    """Total duration [s] per (profiler plane, kernel name) in one traced call of ``fn``."""
    from jax.profiler import ProfileData

    jax.profiler.start_trace(trace_dir)
    jax.block_until_ready(fn(*args))
    jax.profiler.stop_trace()
    [path] = Path(trace_dir).rglob("*.xplane.pb")
    data = ProfileData.from_file(str(path))
    totals: collections.Counter[tuple[str, str]] = collections.Counter()
    for plane in data.planes:
        device = plane.name.startswith("/device:")
        if not (device or plane.name == "/host:CPU"):
            continue
        for line in plane.lines:
            for ev in line.events:
                totals[(plane.name, ev.name)] += ev.duration_ns * 1e-9
    return dict(totals)


def main() -> None:
    set_xla_flags()  # the XLA flags of `icf run`; every core kept, as bench_agents.py
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, default=64)
    parser.add_argument("--points", type=int, default=10_000, help="raw shelf points")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--top", type=int, default=12)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_agents import agents
    from bench_control import SHELF, shelf_cloud

    import icf_jax as ij
    from icf_jax.agents.batch import predict_batch
    from icf_jax.agents.rollout import step
    from icf_jax.bench.report import device_description, today, update_section
    from icf_jax.world.cloud import cloud_template
    from icf_jax.world.downsample import default_voxel, voxel_downsample
    from icf_jax.world.scene import World, with_fixed_cloud

    device = device_description()
    print(f"device: {device}")
    model = ij.panda()
    base = World(
        model=model,
        template=cloud_template(SHELF[:1], 0.1, capacity=512),
        obstacles=ij.stack_obstacles(SHELF),
        goal_pos=jnp.array([0.5, 0.0, 0.33]),
        goal_rot=jnp.asarray(np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]), jnp.float32),
    )
    raw = shelf_cloud(args.points)
    kept = int(voxel_downsample(raw, default_voxel(model)).valid.sum())
    down = voxel_downsample(raw, default_voxel(model), max(1024, -(-kept // 1024) * 1024))
    world = with_fixed_cloud(base, down)
    params, states = agents(world, args.agents)
    t0 = time.perf_counter()
    compiled = (
        jax.jit(predict_batch, static_argnums=(3,))
        .lower(params, states, world, args.steps)
        .compile()
    )
    compile_s = time.perf_counter() - t0

    def run(p, s):
        return compiled(p, s, world)

    jax.block_until_ready(run(params, states))
    params, states = agents(world, args.agents, seed=1)
    t0 = time.perf_counter()
    jax.block_until_ready(run(params, states))
    wall = time.perf_counter() - t0
    agent_steps = args.agents * args.steps
    with tempfile.TemporaryDirectory() as tmp:
        totals = profile(run, (params, states), tmp)
    names = kernel_table(compiled.as_text() or "")
    kernels = {k: v for k, v in totals.items() if k[1] in names and not k[1].startswith(CONTAINERS)}
    busy = sum(kernels.values())
    # flops and bytes of one batched control step (XLA counts a loop's body once, so the
    # rollout's own analysis would not say how many steps it ran)
    one_step = jax.jit(jax.vmap(step, in_axes=(0, 0, None))).lower(params, states, world)
    analysis = one_step.compile().cost_analysis()
    cost: dict = (analysis[0] if isinstance(analysis, list) else analysis) or {}
    flops = float(cost.get("flops", float("nan"))) / args.agents
    moved = float(cost.get("bytes accessed", float("nan"))) / args.agents
    assert world.index is not None
    slots = world.index.spec.max_candidates
    print(
        f"{args.agents} agents x {args.steps} steps, {args.points} raw -> {kept} points, "
        f"{slots} slots per control point: {agent_steps / wall:,.0f} agent-steps/s (timed call "
        f"{wall:.3f} s, kernels of the traced call {busy:.3f} s); compile {compile_s:.1f} s"
    )
    print(f"XLA cost analysis of one control step, per agent: {flops:,.0f} flops, {moved:,.0f} B")
    rows = []
    for (_plane, name), sec in sorted(kernels.items(), key=lambda kv: -kv[1])[: args.top]:
        shape, op = names[name]
        rows.append((name, shape, op, sec, sec / busy))
        print(f"{sec * 1e3:9.2f} ms {100 * sec / busy:5.1f}%  {name:<34} {shape:<28} {op}")
    if args.no_write:
        return
    platform = jax.default_backend()
    lines = [
        f"`python scripts/profile_agents.py --agents {args.agents} --points {args.points} "
        f"--steps {args.steps}`: {args.agents} agents x {args.steps} steps on the bookshelf, "
        f"{args.points:,} raw points voxel-downsampled to {kept:,}, range-culled with "
        f"{slots} slots per control point; one traced call.",
        f"Device: {device}. Date: {today()}.",
        "",
        f"Throughput {agent_steps / wall:,.0f} agent-steps/s ({wall * 1e6 / agent_steps:.1f} us "
        f"per agent-step; compile {compile_s:.1f} s). XLA's cost analysis of one batched control "
        f"step (the trace the cost needs, recorded after the loop, not included): {flops:,.0f} "
        f"flops and {moved:,.0f} bytes per agent-step, so at this throughput "
        f"{flops * agent_steps / wall / 1e9:.1f} GFLOP/s and "
        f"{moved * agent_steps / wall / 1e9:.1f} GB/s reached. The traced call's kernels, each "
        f"summed over the loop's steps ({busy:.3f} s in all; the timed call took {wall:.3f} s):",
        "",
        "| kernel | output | JAX operation | time [ms] | share of kernel time |",
        "|---|---|---|---:|---:|",
    ]
    lines += [
        f"| `{n}` | `{s}` | `{o}` | {sec * 1e3:.1f} | {100 * f:.1f} % |" for n, s, o, sec, f in rows
    ]
    body = "\n".join([f"### Where an agent batch's time goes ({platform})", "", *lines])
    update_section(DOCS, f"profile-agents-{platform}", body, "Benchmarks")
    print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()
