"""ICF (or any method) with simulated depth cameras beside the full-knowledge runs, several seeds
per scenario: `python scripts/bench_camera.py --seeds 10 --jobs 2` writes
docs/data/camera-runs.jsonl and prints the table (success per scenario, cameras vs primitives).

Each run is `icf run SCENARIO --method M --seed S [--sensor camera]` as a user would start it;
the seed also seeds the camera noise. Compile and run time are not separated: the table reports
outcomes, not speed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from icf_jax.bench.report import update_section

SCENES = ("static1", "static2", "dynamic2", "complex")  # the paper-scale scenes


def one(scene: str, method: str, seed: int, sensor: str, out: Path) -> dict:
    folder = out / f"{scene}-{method}-{sensor}-{seed}"
    cmd = [sys.executable, "-m", "icf_jax.cli", "run", scene, "--method", method, "--seed",
           str(seed), "--sensor", sensor, "--out", str(folder), "--quiet"]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    # exit 1 is also Python's code for an uncaught exception: no result.json then
    if proc.returncode not in (0, 1) or not (folder / "result.json").is_file():
        return {"scene": scene, "method": method, "seed": seed, "sensor": sensor,
                "error": proc.stderr.strip().splitlines()[-1:]}  # fmt: skip
    res = json.loads((folder / "result.json").read_text())
    return {"scene": scene, "method": method, "seed": seed, "sensor": sensor, "map": _map(sensor),
            "success": res["success"], "reason": res["reason"], "duration": res["duration"],
            "min_clearance": res["min_clearance"], "closest_pair": res.get("closest_pair"),
            "wall_s": time.perf_counter() - t0}  # fmt: skip


def _map(sensor: str) -> str:
    """What the planner and the agents' clearance cost read: the camera frames' distance map, or
    the primitives (full knowledge; also camera runs recorded before 2026-12-19, which sensed
    only the forces' cloud through the cameras)."""
    return "sensed" if sensor == "camera" else "primitives"


def _column(r: dict) -> str:
    """The table column of a run: the sensor, and for camera runs what their map was (today's
    sensed map; the first sensed map, 64 x 48 px with interpolated distances; that one without
    shadows; or, before 2026-12-19, the primitives)."""
    if r["sensor"] != "camera":
        return r["sensor"]
    return {
        "sensed": "camera",
        "sensed, this VM": "camera (2-core VM)",
        "sensed, second map": "camera, second map",
        "sensed, second map, this VM": "camera, second map (2-core VM)",
        "sensed, second map, raw cloud, this VM": "camera, second map, raw cloud (2-core VM)",
        "sensed, first (64 x 48)": "camera, first map",
        "sensed, no shadows": "camera, first map without shadows",
    }.get(r.get("map", ""), "camera, known map")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="icf-rrtconnect")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--sensors", nargs="+", default=["camera", "primitives"])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/bench-camera")
    ap.add_argument("--log", default="docs/data/camera-runs.jsonl")
    ap.add_argument("--report", default="docs/results.md", help="'' to print only")
    ap.add_argument("--beside", nargs="*", default=[], help="other run logs to show beside")
    ap.add_argument("--table-only", action="store_true", help="run nothing; print the table")
    args = ap.parse_args()
    out, log = Path(args.out), Path(args.log)
    out.mkdir(parents=True, exist_ok=True)
    done = set()
    if log.exists():
        for line in log.read_text().splitlines():
            r = json.loads(line)
            done.add((r["scene"], r["method"], r["seed"], _column(r)))
    jobs = [(s, args.method, k, sensor) for s in args.scenes for sensor in args.sensors
            for k in range(args.seeds) if (s, args.method, k, _column({"sensor": sensor,
                                                                    "map": _map(sensor)}))
            not in done]  # fmt: skip
    if args.table_only:
        jobs = []
    with ThreadPoolExecutor(max(1, args.jobs)) as pool, log.open("a") as f:
        # recorded as each run ends, so an interrupted sweep keeps every finished run
        for fut in as_completed([pool.submit(one, *j, out) for j in jobs]):
            r = fut.result()
            f.write(json.dumps(r) + "\n")
            f.flush()
            print(r, flush=True)
    rows = [json.loads(x) for x in log.read_text().splitlines()]
    for extra in args.beside:  # earlier runs shown beside, read only
        rows += [json.loads(x) for x in Path(extra).read_text().splitlines()]
    order = ("camera", "camera (2-core VM)", "camera, second map", "camera, second map (2-core VM)",
             "camera, second map, raw cloud (2-core VM)", "camera, first map",
             "camera, first map without shadows", "camera, known map", "primitives")  # fmt: skip
    columns = [c for c in order if any(_column(r) == c for r in rows)]
    body = table(rows, args.scenes, columns, args.method)
    print("\n" + body)
    if args.report:
        beside = "".join(f", `{b}`" for b in args.beside)
        head = _HEAD.format(log=log, seeds=args.seeds - 1, scenes=", ".join(args.scenes),
                            beside=beside)  # fmt: skip
        update_section(args.report, "bench-camera", head + body, "Results")


_HEAD = """### Depth cameras against full knowledge (`scripts/bench_camera.py`)

ICF on what two depth cameras (`front`, `left`) see (`icf run SCENARIO --sensor camera`) beside the
same runs with full knowledge of the surfaces (`--sensor primitives`) in {scenes}; seeds from 0 up
to {seeds} (each success cell counts the runs that ran), lockstep; clearance = the smallest
robot-obstacle distance of a run as MuJoCo judges the true geometry. `camera`: forces, plans and the
agents' clearance cost from the cameras alone (160 x 120 px; the frames' cloud and distance map:
shadows carved by the depth images, nearest points, tangent planes grouped into convex pieces,
movers as spheres or boxes) on the device host's 16 CPU cores; `camera (2-core VM)`: the same on
this VM (JAX 0.10.2, two runs at a time, 2026-12-20); `camera, second map`: the map before the
grouping and the boxes (the lowest tangent plane of 8 cells, movers as spheres; device host,
2026-12-19), `camera, second map (2-core VM)` its dynamic2 runs on this VM, and `camera, second
map, raw cloud (2-core VM)` those with the forces on the raw camera cloud (`DepthSensor(voxel=0)`:
no downsampling; static2's wall then overflows the 512-candidate budget in 249 of 580 steps, so it
is not the default); `camera, first map`: the first such map (64 x 48 px,
interpolated distances, shadows carved by any ray through a cell; this 2-core VM, 2026-12-19,
stopped sweeps); `camera, first map without shadows`: that one before shadows (its dynamic2 runs
with movers, stopped after 6); `camera, known map`: the runs of 2026-12-15, whose plans and
clearance cost read the primitives. A cell counts the runs that ran (stopped sweeps show fewer than
10). Runs: `{log}`{beside}.

"""


def table(rows: list[dict], scenes: list[str], columns: list[str], method: str) -> str:
    """Markdown: successes per scenario and column (:func:`_column`), with the runs' smallest and
    median clearance."""
    head = "| scenario | " + " | ".join(
        f"{s}: success | {s}: clearance min / median [mm]" for s in columns
    )
    lines = [head + " |", "|---|" + "---:|---:|" * len(columns)]
    for scene in scenes:
        cells = []
        for column in columns:
            rs = [r for r in rows if r["scene"] == scene and _column(r) == column
                  and r["method"] == method and "success" in r]  # fmt: skip
            c = sorted(1e3 * r["min_clearance"] for r in rs if r.get("min_clearance") is not None)
            clear = f"{c[0]:.1f} / {statistics.median(c):.1f}" if c else "-"
            cells += [f"{sum(r['success'] for r in rs)} / {len(rs)}", clear]
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
