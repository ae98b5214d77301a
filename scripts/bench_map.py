"""The sensed distance map's cost on the paths that read it: one frame's map
(`DepthSensor.sensed`, the cloud, index and map of two cameras), one validity check of the
pre-planner (`MapValidity.clearance`, NumPy), and the jitted lookup the agents' clearance cost
calls (`map_distance` at the Panda's 59 sphere centres), and a batch of 16 agents predicting 40
steps in the sensed world (`predict_batch`: the map read at every step), on static2 and
complex.

    python scripts/bench_map.py                   # prints; --report docs/benchmarks.md writes
    PYTHONPATH=OLD_CHECKOUT python scripts/bench_map.py --label before   # the previous code

Compile time is reported apart (the first jitted call); run times are medians of repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

import icf_jax
from icf_jax.agents.batch import predict_batch, stack_agents
from icf_jax.agents.rollout import initial_state
from icf_jax.bench.report import device_description, update_section
from icf_jax.global_planning.validity import MapValidity
from icf_jax.planners.reactive import reactive_params
from icf_jax.world.camera import DEFAULT_CAMERAS, DepthSensor, cameras_from_names
from icf_jax.world.distance_map import map_distance
from icf_jax.world.scenarios import load_scenario
from icf_jax.world.scene import build_world


def _median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(scene: str) -> dict[str, float]:
    sc = load_scenario(scene)
    world = build_world(sc)
    sensor = DepthSensor(sc.obstacles, cameras_from_names(DEFAULT_CAMERAS))
    sensed = sensor.sensed(world, 0.0)  # the first frame builds the grid's box
    frame_s = _median(lambda: sensor.sensed(world, 0.0), 5)
    dm = sensed.distance
    assert dm is not None  # a sensor's world carries its map
    validity = MapValidity(sc.robot, dm)
    lo, hi = validity.mj.jnt_range[:7].T
    qs = np.random.default_rng(0).uniform(lo, hi, (200, 7))
    it = iter(np.tile(qs, (50, 1)))
    check_s = _median(lambda: validity.clearance(next(it)), 2000)
    x = jnp.asarray(validity._kin.sphere_centres(qs[0]).copy(), dm.mover_pos.dtype)
    lookup = jax.jit(map_distance)
    t0 = time.perf_counter()
    lookup(dm, x).block_until_ready()
    compile_s = time.perf_counter() - t0
    lookup_s = _median(lambda: lookup(dm, x).block_until_ready(), 2000)
    params = stack_agents([reactive_params(sensed, sc.q_start, "cf-fixed")] * 16)
    start = stack_agents([initial_state(sensed.model, sc.q_start)] * 16)
    batch = jax.jit(predict_batch, static_argnums=3)
    jax.block_until_ready(batch(params, start, sensed, 40))
    agents_s = _median(lambda: jax.block_until_ready(batch(params, start, sensed, 40)), 20)
    return {"frame": frame_s, "check": check_s, "compile": compile_s, "lookup": lookup_s,
            "agents": agents_s}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--label", default="this code")
    ap.add_argument("--report", default="", help="a Markdown file to write the table into")
    args = ap.parse_args()
    print(f"{args.label}: icf_jax at {icf_jax.__file__}; {device_description()}")
    rows = []
    for scene in ("static2", "complex"):
        m = measure(scene)
        rows.append(
            f"| {args.label} | {scene} | {m['frame'] * 1e3:.0f} | {m['check'] * 1e6:.0f} | "
            f"{m['compile']:.2f} | {m['lookup'] * 1e6:.0f} | {m['agents'] * 1e3:.1f} |"
        )
        print(rows[-1], flush=True)
    if args.report:
        body = (
            "### The sensed distance map (`scripts/bench_map.py`)\n\n"
            f"{device_description()}; {time.strftime('%Y-%m-%d %H:%M')}.\n\n"
            "| code | scene | one frame: cloud, index and map [ms] | validity check "
            "(`MapValidity.clearance`) [us] | lookup compile [s] | jitted `map_distance`, 59 "
            "spheres [us] | 16 agents x 40 steps (`predict_batch`) [ms] |\n"
            "|---|---|---:|---:|---:|---:|---:|\n" + "\n".join(rows)
        )
        update_section(args.report, f"bench-map-{args.label.replace(' ', '-')}", body,
                       "Benchmarks")  # fmt: skip


if __name__ == "__main__":
    main()
