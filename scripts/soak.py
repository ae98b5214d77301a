"""Soak test: many randomized scenes through every method in one long-lived process, with the
viewer serving a websocket client for part of it; counts what must never happen.

`python scripts/soak.py --n 1000 [--shards 15]` runs scene i (generator seed i) with
method i mod M, every method of `icf run` in turn (the agent and reactive methods on the
generated scene, the global planners alone on its static variant), in lockstep mode except
every ``--realtime-every``-th run of a closed-loop method, each for ``--time-limit``
simulated seconds. For the first ``--viewer-fraction`` of the runs a live viewer (`icf viz`'s
server) runs its own planner on a thread, switching scenario and method every few runs, and a
websocket client reads everything it sends. ``--shards K`` splits the scenes over K such
processes (scene i to process i mod K) and merges their reports. After each run it records:

- unhandled exceptions (the run's traceback's last line);
- NaN commands: a run ending "numerical" or a non-finite recorded joint position;
- out-of-limit commands: a recorded step whose joint speed |dq| exceeds dq_max (1e-3 relative
  slack for float32), or a joint outside its range that moved further out;
- leaked processes: child processes alive after the run's planner was closed;
- memory (resident set size) and open file descriptors of this process.

Memory and descriptors are judged after a warm-up (the first 10 % of the runs fill the JIT
caches): the growth from there to the end, and the slope of a least-squares line over the
second half. Writes `docs/data/soak.json` and the "soak" block of `docs/reliability.md`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from icf_jax.runtime import configure_low_latency  # noqa: E402

configure_low_latency()

from icf_jax.bench.report import device_description, today, update_section  # noqa: E402
from icf_jax.planners.registry import GLOBAL_METHODS, METHODS, make_planner  # noqa: E402
from icf_jax.sim.open_loop import simulate_global  # noqa: E402
from icf_jax.sim.simulate import simulate  # noqa: E402
from icf_jax.world.generator import random_scenario  # noqa: E402
from icf_jax.world.scene import build_world  # noqa: E402

CLOSED_LOOP = sorted(METHODS)
OPEN_LOOP = sorted(GLOBAL_METHODS)
VIEWER_SCENES = ("static1-compact", "dynamic2-compact", "complex-compact")
VIEWER_METHODS = ("cfp", "cf", "icf-rrtconnect")


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def children() -> list[int]:
    me = str(os.getpid())
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[1] == me and fields[0] != "Z":  # state, ppid
            out.append(int(entry.name))
    return out


def limit_violations(result, model, dt: float) -> int:
    """Steps whose joint speed exceeds dq_max, or that move a joint outside its range further
    out (rows of the recorded trajectory)."""
    q = np.asarray(result.q, float)
    if len(q) < 2:
        return 0
    lo, hi, dq_max = (np.asarray(a, float) for a in (model.q_lower, model.q_upper, model.dq_max))
    dt_rows = np.diff(np.asarray(result.t, float))
    speed = np.abs(np.diff(q, axis=0)) / np.maximum(dt_rows, 1e-9)[:, None]
    fast = np.any(speed > dq_max * (1 + 1e-3) + 1e-6, axis=1)
    step = np.diff(q, axis=0)
    outward = np.any(((q[:-1] > hi) & (step > 1e-9)) | ((q[:-1] < lo) & (step < -1e-9)), axis=1)
    return int(np.sum(fast | outward))


class ViewerLoad:
    """A live viewer playing on its own thread, with a websocket client reading all it sends."""

    def __init__(self, port: int = 8099):
        import viser
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        from icf_jax.viz.app import Viewer

        self.viewer = Viewer(VIEWER_SCENES[0], VIEWER_METHODS[0], port=port, playing=True)
        self.bytes = 0
        self.errors: list[str] = []
        self._stop = threading.Event()
        url = f"ws://127.0.0.1:{self.viewer.port}"
        protocol = Subprotocol(f"viser-v{viser.__version__}")
        self.ws = connect(url, subprotocols=[protocol], max_size=None)
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.switches = 0

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                self.bytes += len(self.ws.recv(timeout=1))
            except TimeoutError:
                continue
            except Exception as err:  # a closed server ends the client
                if not self._stop.is_set():
                    self.errors.append(repr(err))
                return

    def switch(self) -> None:
        self.switches += 1
        k = self.switches
        self.viewer.reset(VIEWER_SCENES[k % 3], VIEWER_METHODS[(k // 3) % 3])

    def close(self) -> dict:
        self._stop.set()
        self.ws.close()
        self.reader.join(timeout=5)
        self.viewer.stop()
        return {"switches": self.switches, "bytes_read": self.bytes, "client_errors": self.errors}


def one_run(i: int, seed0: int, time_limit: float, realtime_every: int) -> dict:
    methods = CLOSED_LOOP + OPEN_LOOP
    method = methods[i % len(methods)]
    record: dict = {"i": i, "seed": seed0 + i, "method": method}
    if method in GLOBAL_METHODS:
        scenario = random_scenario(seed0 + i, time_limit=time_limit, dynamic_probability=0.0)
        result = simulate_global(scenario, method, time_budget=0.5, seed=i)
        record["mode"] = "open-loop"
    else:
        scenario = random_scenario(seed0 + i, time_limit=time_limit)
        world = build_world(scenario)
        mode = "realtime" if realtime_every and i % realtime_every == 0 else "lockstep"
        planner = make_planner(method, world, scenario, seed=i, mode=mode)
        result = simulate(scenario, planner=planner, world=world, mode=mode)
        record["mode"] = mode
    model = build_world(scenario).model if method in GLOBAL_METHODS else world.model
    q = np.asarray(result.q, float)
    record.update(
        reason=result.reason,
        steps=len(q),
        nan=bool(result.reason == "numerical" or not np.all(np.isfinite(q))),
        limit_steps=limit_violations(result, model, 0.01),
    )
    return record


def soak(args) -> dict:
    """This process's share of the runs (scenes i = shard, shard + shards, ...)."""
    t0 = time.perf_counter()
    mine = list(range(args.shard, args.n, args.shards))
    viewer_runs = int(round(len(mine) * args.viewer_fraction))
    load = ViewerLoad(port=8099 + args.shard) if viewer_runs else None
    viewer: dict = {"runs": viewer_runs}
    rows, exceptions, leaks = [], [], []
    rss: list[float] = []
    fds: list[float] = []
    for k, i in enumerate(tqdm(mine, desc=f"soak {args.shard}/{args.shards}", unit="run")):
        if load is not None and k == viewer_runs:
            viewer.update(load.close())
            load = None
        if load is not None and k % 5 == 4:
            load.switch()
        try:
            rows.append(one_run(i, args.seed, args.time_limit, args.realtime_every))
        except Exception as err:
            exceptions.append({"i": i, "error": traceback.format_exception_only(err)[-1].strip()})
        if args.clear_caches:  # diagnosis: is the growth JAX's compiled programs?
            jax.clear_caches()
        alive = children()
        if alive and load is None:  # the viewer's planner may hold an OMPL worker while it runs
            leaks.append({"i": i, "pids": alive})
        rss.append(rss_mb())
        fds.append(open_fds())
    if load is not None:
        viewer.update(load.close())
    warm = max(1, len(mine) // 10)
    half = len(mine) // 2
    x = np.arange(half, len(mine))

    def slope(v: list[float]) -> float:
        return float(np.polyfit(x, np.asarray(v[half:], float), 1)[0] * 100) if len(x) > 2 else 0.0

    return {
        "shard": args.shard,
        "wall_min": (time.perf_counter() - t0) / 60,
        "rows": rows,
        "unhandled_exceptions": exceptions,
        "leaked_process_events": leaks,
        "children_at_end": children(),
        "viewer": viewer,
        "rss_mb": {
            "after_warmup": rss[warm - 1],
            "end": rss[-1],
            "max": max(rss),
            "slope": slope(rss),
        },  # fmt: skip
        "open_fds": {
            "after_warmup": fds[warm - 1],
            "end": fds[-1],
            "max": max(fds),
            "slope": slope(fds),
        },  # fmt: skip
    }


def report(args, shards: list[dict]) -> str:
    rows = [r for s in shards for r in s["rows"]]
    exceptions = [e for s in shards for e in s["unhandled_exceptions"]]
    leaks = sum(len(s["leaked_process_events"]) for s in shards)
    at_end = sum(len(s["children_at_end"]) for s in shards)
    by_method: dict[str, dict[str, int]] = {}
    for r in rows:
        m = by_method.setdefault(r["method"], {"runs": 0})
        m["runs"] += 1
        m[r["reason"]] = m.get(r["reason"], 0) + 1
    summary = {
        "command": f"python scripts/soak.py --n {args.n} --shards {args.shards} --seed "
        f"{args.seed} --time-limit {args.time_limit} --realtime-every {args.realtime_every} "
        f"--viewer-fraction {args.viewer_fraction}"
        + (" --clear-caches" if args.clear_caches else ""),
        "device": device_description(),
        "date": today(),
        "wall_min": max(s["wall_min"] for s in shards),
        "runs": len(rows),
        "nan_runs": sum(r["nan"] for r in rows),
        "limit_violation_steps": sum(r["limit_steps"] for r in rows),
        "realtime_runs": sum(r["mode"] == "realtime" for r in rows),
        "by_method": by_method,
        "shards": [{k: v for k, v in s.items() if k != "rows"} for s in shards],
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    mem = [s["rss_mb"] for s in shards]
    fd = [s["open_fds"] for s in shards]
    view = [s["viewer"] for s in shards]
    lines = [
        f"`{summary['command']}` — {summary['device']}; {summary['date']}; "
        f"{summary['wall_min']:.1f} min wall ({args.shards} process(es), each a long-lived "
        "process running its share of the scenes in turn).",
        "",
        "| check | result |",
        "|---|---:|",
        f"| runs (realtime / while the viewer served a client) | {summary['runs']} "
        f"({summary['realtime_runs']} / {sum(v['runs'] for v in view)}) |",
        f"| unhandled exceptions | {len(exceptions)} |",
        f"| runs with a NaN command or state | {summary['nan_runs']} |",
        f"| steps beyond dq_max or moving out of the joint range | "
        f"{summary['limit_violation_steps']} |",
        f"| leaked processes (after a run / at the end) | {leaks} / {at_end} |",
        "| resident memory per process after warm-up -> end [MB], worst slope over the second "
        f"half [MB per 100 runs] | {min(m['after_warmup'] for m in mem):.0f}-"
        f"{max(m['after_warmup'] for m in mem):.0f} -> {min(m['end'] for m in mem):.0f}-"
        f"{max(m['end'] for m in mem):.0f}, {max(m['slope'] for m in mem):+.1f} |",
        f"| open files per process after warm-up -> end, worst slope per 100 runs | "
        f"{max(f['after_warmup'] for f in fd)} -> {max(f['end'] for f in fd)}, "
        f"{max(f['slope'] for f in fd):+.2f} |",
        f"| viewer: bytes read by its clients, scenario switches, client errors | "
        f"{sum(v.get('bytes_read', 0) for v in view):,} / {sum(v.get('switches', 0) for v in view)}"
        f" / {sum(len(v.get('client_errors', [])) for v in view)} |",
        "",
        "Outcomes per method (short runs: the outcome is not the point): "
        + "; ".join(
            f"{k}: " + ", ".join(f"{c} {n}" for c, n in sorted(v.items()) if c != "runs")
            for k, v in sorted(by_method.items())
        ),
    ]
    if exceptions:
        lines += ["", "Exceptions: " + "; ".join(f"run {e['i']}: {e['error']}" for e in exceptions)]
    text = "\n".join(lines)
    update_section(args.report, "soak", text, "Reliability")
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0, help="generator seed of the first scene")
    ap.add_argument("--time-limit", type=float, default=3.0, help="simulated seconds per run")
    ap.add_argument("--realtime-every", type=int, default=20)
    ap.add_argument("--viewer-fraction", type=float, default=0.1)
    ap.add_argument("--shards", type=int, default=1, help="processes, each its share of scenes")
    ap.add_argument(
        "--clear-caches",
        action="store_true",
        help="diagnosis: drop JAX's compiled programs after every run (memory growth that stops "
        "with it is the compilation cache of new shapes, not a leak)",
    )
    ap.add_argument("--shard", type=int, default=-1, help=argparse.SUPPRESS)  # a worker's index
    ap.add_argument("--out", default="docs/data/soak.json")
    ap.add_argument("--report", default="docs/reliability.md")
    args = ap.parse_args()
    if args.n < 1 or args.time_limit <= 0 or not 0 <= args.viewer_fraction <= 1 or args.shards < 1:
        ap.error("--n >= 1, --time-limit > 0, --viewer-fraction in [0, 1], --shards >= 1")
    if args.shard >= 0:  # one worker process: its share, as JSON on stdout's last line
        print(json.dumps(soak(args)), flush=True)
        return
    if args.shards == 1:
        args.shard = 0
        shards = [soak(args)]
    else:
        procs = [
            subprocess.Popen(
                [sys.executable, __file__, *sys.argv[1:], "--shard", str(k)],
                stdout=subprocess.PIPE,
                text=True,
            )  # fmt: skip
            for k in range(args.shards)
        ]
        shards = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    print(report(args, shards))


if __name__ == "__main__":
    main()
