"""``icf replay FOLDER``: show a recorded run (an ``icf run --out`` folder) in the browser."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import integer, serve, writable


def add(sub) -> None:
    replay = sub.add_parser("replay", help="show a recorded run (an `icf run --out` folder)")
    replay.add_argument("folder", help="folder with result.json and trajectory.npz")
    replay.add_argument("--host", default="127.0.0.1")
    replay.add_argument("--port", type=integer(1, 65535), default=8080)
    replay.add_argument("--urdf", help="show this URDF's visual meshes (same arm)")
    replay.add_argument("--record", help="write the whole run as a .viser recording first")
    replay.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    if args.record:
        writable(Path(args.record).parent, "--record")
    from ..viz.replay import RunReplay, load_run

    run = load_run(args.folder)
    replay = RunReplay(run, host=args.host, port=args.port, urdf=args.urdf)
    print(
        f"icf replay: http://{args.host}:{replay.port} ({run['scenario']}, {run['method']}, "
        f"{run['t'][-1]:.1f} s)",
        flush=True,
    )
    if args.record:
        print(f"recording written: {replay.record(args.record)}", flush=True)
    return serve(replay.stop)
