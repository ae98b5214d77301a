"""Per-step trace of one lockstep run, to find why a run collides or stalls: at every step the
judge's clearance of the real robot (the true geometry) and, with cameras, the sensed map's; the
fallback's state and the selected agent; at each agent cycle how many predictions are
collision-free, and (``--agents N``) the N agents with the highest predicted clearance.

    python scripts/trace_run.py dynamic2 --method icf-rrtconnect --seed 5 --sensor camera
    python scripts/trace_run.py dynamic2 --seed 7 --sensor camera --start 3.5 --agents 4

Prints one line every ``--every`` steps (and every line of the ``--start``/``--end`` window);
the same run as ``icf run`` with these arguments (lockstep). Host NumPy and MuJoCo besides the
run itself; no timing.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from icf_jax.global_planning.validity import SphereValidity
from icf_jax.planners.registry import make_planner
from icf_jax.sim.simulate import start_lockstep
from icf_jax.world.camera import DEFAULT_CAMERAS, DepthSensor, cameras_from_names
from icf_jax.world.distance_map import map_distance
from icf_jax.world.scenarios import load_scenario
from icf_jax.world.scene import build_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--method", default="icf-rrtconnect")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sensor", choices=("primitives", "camera"), default="primitives")
    ap.add_argument("--cameras", nargs="+", default=list(DEFAULT_CAMERAS))
    ap.add_argument("--every", type=int, default=10, help="steps between lines")
    ap.add_argument("--start", type=float, default=np.inf, help="every step from this time [s]")
    ap.add_argument("--end", type=float, default=np.inf, help="... up to this time [s]")
    ap.add_argument("--agents", type=int, default=0, help="agents listed per cycle in the window")
    args = ap.parse_args()
    if args.every < 1 or args.agents < 0:
        ap.error(f"--every {args.every} / --agents {args.agents}: expected >= 1 / >= 0")
    sc = load_scenario(args.scenario)
    world = build_world(sc)
    planner = make_planner(args.method, world, sc, seed=args.seed)
    sensor = None
    if args.sensor == "camera":
        cams = cameras_from_names(args.cameras)
        sensor = DepthSensor(sc.obstacles, cams, seed=args.seed)
    run = start_lockstep(sc, planner, world, sensor=sensor)
    spheres = SphereValidity(sc.robot, ())
    lookup = jax.jit(map_distance)
    listed: list = [None]  # the last evaluation whose agents were listed
    try:
        while True:
            done = run.step()
            _line(run, planner, spheres, lookup, args, done, listed)
            if done:
                break
    finally:
        planner.close()
    print(f"end: {run.loop.reason}, closest pair {run.loop.pair}, {run.loop.min_cl * 1e3:.1f} mm")


def _line(run, planner, spheres, lookup, args, done: bool, listed: list) -> None:
    k, t = run.k - 1, float(run.state.t)
    window = args.start <= t <= args.end
    if not (window or done or k % args.every == 0):
        return
    sensed = ""
    if run.world.distance is not None:
        c = jnp.asarray(spheres.sphere_centres(np.asarray(run.state.q, float)).copy())
        d = np.asarray(lookup(run.world.distance, c.astype(run.world.distance.near.dtype), t))
        sensed = f" map {np.min(d - spheres.radius) * 1e3:7.1f} mm"
    info = run.decision.info
    ev = info.get("evaluation")
    safe = "" if ev is None else f" safe {int((ev.active & (ev.min_clearance > 0)).sum())}"
    print(f"{k:5d} t {t:6.2f} judge {run.loop.cls[-1] * 1e3:7.1f} mm{sensed} fallback "
          f"{int(run.state.fallback > 0.5)}{safe}/{info.get('active', '-')} goal "
          f"{run.loop.err_pos:.3f} m  {info.get('best_label', '')}")  # fmt: skip
    if ev is None or not window or not args.agents or listed[0] is ev:
        return
    listed[0] = ev  # once per agent cycle
    live = np.flatnonzero(ev.active)
    for j in live[np.argsort(-ev.min_clearance[live])][: args.agents]:
        slot = planner.pool.slots[j]
        print(f"        {'*' if j == info.get('best') else ' '} predicted clearance "
              f"{ev.min_clearance[j] * 1e3:7.1f} mm, goal {ev.goal_distance[j]:.3f} m, cost "
              f"{ev.cost[j]:9.3g}  {slot.label if slot else ''}")  # fmt: skip


if __name__ == "__main__":
    main()
