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

Each shard appends a record per run to its log in ``--logs`` (default ``out/soak``) as the run
ends; the same command again skips the runs logged (a cut soak resumes; a complete one only
reports). Memory and descriptors are a process's: judged in each shard's longest-lived process,
after its warm-up (the first quarter of its runs, in which the methods and scene shapes compile
their programs): the growth from there to the end, and the slope of a least-squares line over
its second half. Writes `docs/data/soak.json` and the "soak" block of `docs/reliability.md`.
"""

from __future__ import annotations

import argparse
import itertools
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

from icf_jax._files import atomic_write_text  # noqa: E402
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


COMPILES = {"n": 0}


def _count_compiles(event: str, duration_secs: float, **_: str | int) -> None:
    if "backend_compile" in event:  # one XLA compilation (or a load from the persistent cache)
        COMPILES["n"] += 1


jax.monitoring.register_event_duration_secs_listener(_count_compiles)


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


def shard_log(args, shard: int) -> Path:
    return Path(args.logs) / f"shard-{shard}-of-{args.shards}.jsonl"


def read_log(path: Path) -> list[dict]:
    """A shard's records; a line cut by a killed process is dropped (it is run again)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def soak(args) -> None:
    """This process's share of the runs (scenes i = shard, shard + shards, ...), each record
    appended to the shard's log as it ends; runs already logged are skipped (a cut soak
    resumes)."""
    t0 = time.perf_counter()
    log = shard_log(args, args.shard)
    done = {r["i"] for r in read_log(log) if "i" in r}
    mine = [i for i in range(args.shard, args.n, args.shards) if i not in done]
    viewer_runs = int(round(len(mine) * args.viewer_fraction)) if not done else 0
    load = ViewerLoad(port=8099 + args.shard) if viewer_runs else None
    pid = os.getpid()

    def write(record: dict) -> None:
        with log.open("a") as f:
            f.write(json.dumps({"pid": pid, **record}) + "\n")

    for k, i in enumerate(tqdm(mine, desc=f"soak {args.shard}/{args.shards}", unit="run")):
        if load is not None and k == viewer_runs:
            write({"viewer": {"runs": viewer_runs, **load.close()}})
            load = None
        if load is not None and k % 5 == 4:
            load.switch()
        record: dict = {"i": i}
        compiles = COMPILES["n"]
        try:
            record.update(one_run(i, args.seed, args.time_limit, args.realtime_every))
        except Exception as err:
            record["exception"] = traceback.format_exception_only(err)[-1].strip()
        record["viewer_load"] = load is not None
        record["compiles"] = COMPILES["n"] - compiles
        if args.clear_caches:  # diagnosis: is the growth JAX's compiled programs?
            jax.clear_caches()
        alive = children()
        # the viewer's planner may hold an OMPL worker while it runs
        record["leaked"] = alive if load is None else []
        write({**record, "rss_mb": rss_mb(), "open_fds": open_fds()})
    if load is not None:
        write({"viewer": {"runs": viewer_runs, **load.close()}})
    write({"end": True, "children_at_end": children(), "wall_min": (time.perf_counter() - t0) / 60})


def trend(values: list[float]) -> dict:
    """Growth of one process's series after its warm-up (the first quarter of its runs: new
    methods and scene shapes compile their programs), and the least-squares slope per 100 runs
    over its second half."""
    warm = max(1, len(values) // 4)
    half = len(values) // 2
    x = np.arange(half, len(values))
    slope = np.polyfit(x, np.asarray(values[half:], float), 1)[0] * 100 if len(x) > 2 else 0.0
    return {"after_warmup": values[warm - 1], "end": values[-1], "max": max(values),
            "slope": float(slope)}  # fmt: skip


def steady_growth(runs: list[dict]) -> float | None:
    """Resident memory added per 100 runs by the runs of one process that compiled nothing
    (the rest is the compilation cache of new programs, bounded by the distinct shapes);
    None where the log has no compile counts."""
    if any("compiles" not in r for r in runs):
        return None
    deltas = [b["rss_mb"] - a["rss_mb"] for a, b in itertools.pairwise(runs) if b["compiles"] == 0]
    return 100 * sum(deltas) / len(deltas) if deltas else 0.0


def report(args) -> str:
    logs = [read_log(shard_log(args, k)) for k in range(args.shards)]
    runs = [r for log in logs for r in log if "i" in r]
    rows = [r for r in runs if "exception" not in r]
    exceptions = [r for r in runs if "exception" in r]
    leaks = sum(bool(r["leaked"]) for r in runs)
    ends = [r for log in logs for r in log if r.get("end")]
    at_end = sum(len(r["children_at_end"]) for r in ends)
    views = [r["viewer"] for log in logs for r in log if "viewer" in r]
    mem, fd = [], []
    for log in logs:  # each shard's longest process: memory is a process's
        by_pid: dict[int, list[dict]] = {}
        for r in log:
            if "i" in r:
                by_pid.setdefault(r["pid"], []).append(r)
        if by_pid:
            longest = max(by_pid.values(), key=len)
            mem.append(trend([r["rss_mb"] for r in longest]))
            mem[-1]["steady"] = steady_growth(longest)
            fd.append(trend([r["open_fds"] for r in longest]))
    by_method: dict[str, dict[str, int]] = {}
    for r in rows:
        m = by_method.setdefault(r["method"], {"runs": 0})
        m["runs"] += 1
        m[r["reason"]] = m.get(r["reason"], 0) + 1
    processes = len({(k, r["pid"]) for k, log in enumerate(logs) for r in log})
    summary = {
        "command": f"python scripts/soak.py --n {args.n} --shards {args.shards} --seed "
        f"{args.seed} --time-limit {args.time_limit} --realtime-every {args.realtime_every} "
        f"--viewer-fraction {args.viewer_fraction}"
        + (" --clear-caches" if args.clear_caches else ""),
        "device": device_description(),
        "date": today(),
        "wall_min": max((r["wall_min"] for r in ends), default=float("nan")),
        "runs": len(runs),
        "missing": args.n - len(runs),
        "processes": processes,
        "unhandled_exceptions": [{"i": r["i"], "error": r["exception"]} for r in exceptions],
        "nan_runs": sum(r["nan"] for r in rows),
        "limit_violation_steps": sum(r["limit_steps"] for r in rows),
        "realtime_runs": sum(r["mode"] == "realtime" for r in rows),
        "viewer_runs": sum(r.get("viewer_load", False) for r in runs),
        "leaked_process_events": leaks,
        "children_at_end": at_end,
        "viewer": views,
        "rss_mb": mem,
        "open_fds": fd,
        "by_method": by_method,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(args.out), json.dumps(summary, indent=1) + "\n")
    resumed = processes > args.shards
    lines = [
        f"`{summary['command']}` — {summary['device']}; {summary['date']}; "
        f"{summary['wall_min']:.1f} min wall of the longest shard ({args.shards} long-lived "
        "process(es), each running its share of the scenes in turn"
        + (f"; cut and resumed: {processes} processes in all" if resumed else "")
        + ").",
        "",
        "| check | result |",
        "|---|---:|",
        f"| runs (realtime / while the viewer served a client) | {summary['runs']} of {args.n} "
        f"({summary['realtime_runs']} / {summary['viewer_runs']}) |",
        f"| unhandled exceptions | {len(exceptions)} |",
        f"| runs with a NaN command or state | {summary['nan_runs']} |",
        f"| steps beyond dq_max or moving out of the joint range | "
        f"{summary['limit_violation_steps']} |",
        f"| leaked processes (after a run / at the end) | {leaks} / {at_end} |",
        "| resident memory per process after warm-up (a quarter of its runs) -> end [MB], worst "
        "slope over the second half [MB per 100 runs] | "
        f"{min(m['after_warmup'] for m in mem):.0f}-{max(m['after_warmup'] for m in mem):.0f} "
        f"-> {min(m['end'] for m in mem):.0f}-{max(m['end'] for m in mem):.0f}, "
        f"{max(m['slope'] for m in mem):+.1f} |",
        "| resident memory added by runs that compiled nothing, worst process [MB per 100 such "
        "runs] | "
        + (
            f"{max(steady):+.1f} ({sum(r.get('compiles', 0) == 0 for r in rows)} such runs) |"
            if (steady := [m["steady"] for m in mem if m["steady"] is not None])
            else "not recorded |"
        ),
        f"| open files per process after warm-up -> end, worst slope per 100 runs | "
        f"{max(f['after_warmup'] for f in fd)} -> {max(f['end'] for f in fd)}, "
        f"{max(f['slope'] for f in fd):+.2f} |",
        f"| viewer: bytes read by its clients, scenario switches, client errors | "
        f"{sum(v.get('bytes_read', 0) for v in views):,} / "
        f"{sum(v.get('switches', 0) for v in views)} / "
        f"{sum(len(v.get('client_errors', [])) for v in views)} |",
        "",
        "Outcomes per method (short runs: the outcome is not the point): "
        + "; ".join(
            f"{k}: " + ", ".join(f"{c} {n}" for c, n in sorted(v.items()) if c != "runs")
            for k, v in sorted(by_method.items())
        ),
    ]
    if exceptions:
        lines += [
            "",
            "Exceptions: " + "; ".join(f"run {r['i']}: {r['exception']}" for r in exceptions),
        ]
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
    ap.add_argument("--logs", default="out/soak", help="the shards' run logs (resumed if there)")
    ap.add_argument("--out", default="docs/data/soak.json")
    ap.add_argument("--report", default="docs/reliability.md")
    args = ap.parse_args()
    if args.n < 1 or args.time_limit <= 0 or not 0 <= args.viewer_fraction <= 1 or args.shards < 1:
        ap.error("--n >= 1, --time-limit > 0, --viewer-fraction in [0, 1], --shards >= 1")
    Path(args.logs).mkdir(parents=True, exist_ok=True)
    if args.shard < 0:  # the logs of another command are not resumed
        keys = ("n", "seed", "time_limit", "realtime_every", "viewer_fraction", "shards")
        mine = {k: getattr(args, k) for k in keys}
        stamp = Path(args.logs) / "command.json"
        if stamp.exists() and json.loads(stamp.read_text()) != mine:
            ap.error(f"{args.logs} holds the logs of another soak ({stamp.read_text().strip()}); "
                     "give another --logs")  # fmt: skip
        atomic_write_text(stamp, json.dumps(mine))
    if args.shard >= 0:  # one worker process: its share, into its log
        soak(args)
        return
    if args.shards == 1:
        args.shard = 0
        soak(args)
    else:
        procs = [
            subprocess.Popen([sys.executable, __file__, *sys.argv[1:], "--shard", str(k)])
            for k in range(args.shards)
        ]
        for p in procs:
            p.wait()
    print(report(args))


if __name__ == "__main__":
    main()
