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
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

SCENES = ("static1", "static2", "dynamic2", "complex")


def one(scene: str, method: str, seed: int, sensor: str, out: Path) -> dict:
    folder = out / f"{scene}-{method}-{sensor}-{seed}"
    cmd = [sys.executable, "-m", "icf_jax.cli", "run", scene, "--method", method, "--seed",
           str(seed), "--sensor", sensor, "--out", str(folder), "--quiet"]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode not in (0, 1):
        return {"scene": scene, "method": method, "seed": seed, "sensor": sensor,
                "error": proc.stderr.strip().splitlines()[-1:]}  # fmt: skip
    res = json.loads((folder / "result.json").read_text())
    return {"scene": scene, "method": method, "seed": seed, "sensor": sensor,
            "success": res["success"], "reason": res["reason"], "duration": res["duration"],
            "wall_s": time.perf_counter() - t0}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="icf-rrtconnect")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--sensors", nargs="+", default=["camera", "primitives"])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/bench-camera")
    ap.add_argument("--log", default="docs/data/camera-runs.jsonl")
    args = ap.parse_args()
    out, log = Path(args.out), Path(args.log)
    out.mkdir(parents=True, exist_ok=True)
    done = set()
    if log.exists():
        for line in log.read_text().splitlines():
            r = json.loads(line)
            done.add((r["scene"], r["method"], r["seed"], r["sensor"]))
    jobs = [(s, args.method, k, sensor) for s in args.scenes for sensor in args.sensors
            for k in range(args.seeds) if (s, args.method, k, sensor) not in done]  # fmt: skip
    with ThreadPoolExecutor(args.jobs) as pool, log.open("a") as f:
        for r in pool.map(lambda j: one(j[0], j[1], j[2], j[3], out), jobs):
            f.write(json.dumps(r) + "\n")
            f.flush()
            print(r, flush=True)
    rows = [json.loads(x) for x in log.read_text().splitlines()]
    print(f"\n| scenario | {' | '.join(args.sensors)} |\n|---|" + "---:|" * len(args.sensors))
    for s in args.scenes:
        cells = []
        for sensor in args.sensors:
            rs = [r for r in rows if r["scene"] == s and r["sensor"] == sensor
                  and r["method"] == args.method]  # fmt: skip
            cells.append(f"{sum(r.get('success', False) for r in rs)} / {len(rs)}")
        print(f"| {s} | {' | '.join(cells)} |")


if __name__ == "__main__":
    main()
