"""How far the cameras' distance map is from the truth: the planner's clearance by the map
(``MapValidity``) against the exact one (``SphereValidity`` on the primitives), on random
configurations near the obstacles of each scene, and at the closest steps of recorded runs.

    python scripts/camera_map_check.py                       # random configurations, 4 scenes
    python scripts/camera_map_check.py --runs out/bench-camera/dynamic2-icf-rrtconnect-camera-0

Prints, per scene, the share of configurations 0-10 cm from an obstacle (clear of it: the map
holds no penetration depth) where the map is optimistic by more than 1 cm or 5 mm, pessimistic by
more than 5 cm or 2 cm, the median error, with and without shadows, and the map's clearance of
the start and goal; per run folder (``icf run --out``), the judge's and the
map's clearance at the run's closest step and 10 steps before (the map rebuilt from the frame of
that time, with the run's seed). Host NumPy and MuJoCo; no timing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from icf_jax.global_planning.ompl_plan import obstacles_at
from icf_jax.global_planning.validity import MapValidity, SphereValidity
from icf_jax.world.camera import DEFAULT_CAMERAS, DepthSensor, cameras_from_names
from icf_jax.world.scenarios import load_scenario
from icf_jax.world.scene import build_world

SCENES = (("static1", 0.0), ("static2", 0.0), ("dynamic2", 4.5), ("complex", 0.0))


def random_configurations(n: int) -> None:
    for name, t in SCENES:
        sc = load_scenario(name)
        world = build_world(sc)
        truth = SphereValidity(sc.robot, obstacles_at(sc.obstacles, t))
        lo, hi = truth.mj.jnt_range[: len(sc.q_start)].T
        qs = np.random.default_rng(0).uniform(lo, hi, (n, len(sc.q_start)))
        exact = truth.clearance_batch(qs)
        near = (exact >= 0) & (exact < 0.1)  # clear of the obstacles: no depth to compare
        ends = np.stack([sc.q_start, sc.q_goal])
        for shadow in (0.3, 0.0):
            cams = cameras_from_names(DEFAULT_CAMERAS)
            sensor_map = _sensed(DepthSensor(sc.obstacles, cams, shadow=shadow), world, t)
            err = (MapValidity(sc.robot, sensor_map).clearance_batch(qs) - exact)[near]
            end = MapValidity(sc.robot, sensor_map).clearance_batch(ends)
            print(f"{name:9s} shadow {shadow:.1f} m: {near.sum()} configurations 0-10 cm away; "
                  f"optimistic > 1 cm {np.mean(err > 0.01):.1%}, > 5 mm {np.mean(err > 0.005):.1%}"
                  f", pessimistic > 5 cm {np.mean(err < -0.05):.0%}, > 2 cm "
                  f"{np.mean(err < -0.02):.0%}, median {np.median(err) * 1e3:.1f} mm; "
                  f"start/goal map clearance {np.round(end, 4)} "
                  f"(true {np.round(truth.clearance_batch(ends), 4)})")  # fmt: skip


def _sensed(sensor: DepthSensor, world, t: float):
    """The distance map of ``sensor``'s frame at ``t``."""
    distance = sensor.sensed(world, t).distance
    assert distance is not None
    return distance


def recorded(folders: list[str]) -> None:
    for folder in folders:
        res = json.loads((Path(folder) / "result.json").read_text())
        tr = np.load(Path(folder) / "trajectory.npz")
        sc = load_scenario(res["scenario"])
        seed = int(Path(folder).name.rsplit("-", 1)[-1]) if folder[-1].isdigit() else 0
        k = int(np.argmin(tr["clearance"]))
        t = float(tr["t"][k])
        sensor = DepthSensor(sc.obstacles, cameras_from_names(DEFAULT_CAMERAS), seed=seed)
        sensed = _sensed(sensor, build_world(sc), t)
        steps = [max(0, k - 10), k]
        truth = SphereValidity(sc.robot, obstacles_at(sc.obstacles, t))
        print(f"{folder}: t = {t:.2f} s, closest pair {res['closest_pair']}; judge "
              f"{np.round(truth.clearance_batch(tr['q'][steps]), 4)} m, map "
              f"{np.round(MapValidity(sc.robot, sensed).clearance_batch(tr['q'][steps]), 4)} m "
              "(10 steps before, at the closest step)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1500, help="random configurations per scene")
    ap.add_argument("--runs", nargs="*", default=[], help="run folders to check instead")
    args = ap.parse_args()
    if args.runs:
        recorded(args.runs)
    else:
        random_configurations(args.n)


if __name__ == "__main__":
    main()
