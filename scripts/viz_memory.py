"""Soak test of the viewer: run it for ``--minutes`` with a connected websocket client and the
run restarting whenever it ends; sample the process's resident memory. Writes docs/viz.md
(section ``memory``).

    python scripts/viz_memory.py --minutes 10 [--scenario dynamic2 --method cfp]
"""

from __future__ import annotations

import argparse
import resource
import socket
import threading
import time
from pathlib import Path

import viser
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from icf_jax.bench.report import device_description, today, update_section
from icf_jax.runtime import configure_low_latency

DOCS = Path(__file__).resolve().parents[1] / "docs" / "viz.md"


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--scenario", default="dynamic2-compact")
    parser.add_argument("--method", default="cfp")
    args = parser.parse_args()
    configure_low_latency()
    from icf_jax.viz.app import Viewer

    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    viewer = Viewer(args.scenario, args.method, port=port, repeat=True)
    received = [0]
    stop = threading.Event()

    def client() -> None:  # a browser stand-in that reads every frame
        url = f"ws://127.0.0.1:{viewer.port}"
        with connect(
            url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None
        ) as ws:
            while not stop.is_set():
                try:
                    received[0] += len(ws.recv(timeout=1))
                except TimeoutError:
                    pass

    threading.Thread(target=client, daemon=True).start()
    samples = []
    t0 = time.time()
    while time.time() - t0 < args.minutes * 60:
        samples.append((time.time() - t0, rss_mib(), viewer.frames, viewer.runs))
        print(f"{samples[-1][0]:6.0f} s  RSS {samples[-1][1]:7.1f} MiB  frames {viewer.frames}")
        time.sleep(10)
    stop.set()
    viewer.stop()
    after_warmup = [s for s in samples if s[0] >= 60] or samples
    lo = min(s[1] for s in after_warmup)
    hi = max(s[1] for s in after_warmup)
    rows = [
        f"| {t:.0f} | {m:.1f} | {f} | {r} |"
        for t, m, f, r in samples[:: max(1, len(samples) // 12)]
    ]
    body = "\n".join(
        [
            "### Memory over a long run",
            "",
            f"`python scripts/viz_memory.py --minutes {args.minutes:g} --scenario {args.scenario} "
            f"--method {args.method}`: the viewer playing (run restarted whenever it ends) with "
            f"one websocket client reading every frame ({received[0] / 2**20:.0f} MiB received). "
            f"Device: {device_description()}. Date: {today()}.",
            "",
            f"Resident memory after the first minute: {lo:.1f} to {hi:.1f} MiB "
            f"(spread {hi - lo:.1f} MiB) over {samples[-1][0] / 60:.1f} min, "
            f"{samples[-1][2]} frames, {samples[-1][3]} runs.",
            "",
            "| time [s] | RSS [MiB] | frames | runs |",
            "|---:|---:|---:|---:|",
            *rows,
        ]
    )
    print(body)
    update_section(DOCS, "memory", body, "Browser visualisation")


if __name__ == "__main__":
    main()
