"""``icf viz SCENARIO``: run a planner live in the browser (viser)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import SCENARIO_HELP, add_scene_options, integer, low_latency, seconds, serve, writable


def add(sub) -> None:
    viz = sub.add_parser("viz", help="run a planner live in the browser (viser)")
    viz.add_argument("scenario", help=SCENARIO_HELP)
    viz.add_argument("--method", default="cfp", help="any method of `icf run` (default: cfp)")
    viz.add_argument("--host", default="127.0.0.1")
    viz.add_argument("--port", type=integer(1, 65535), default=8080)
    viz.add_argument("--paused", action="store_true", help="start paused")
    viz.add_argument("--record", help="first write a .viser recording of --seconds to this file")
    viz.add_argument("--seconds", type=seconds(3600), default=5.0, help="length of --record [s]")
    viz.add_argument(
        "--urdf", help="show this URDF's visual meshes (same arm), e.g. .../panda_mbm/panda.urdf"
    )
    add_scene_options(viz)
    viz.set_defaults(func=_viz)


def _viz(args: argparse.Namespace) -> int:
    from ..planners.registry import METHODS
    from ..world.scene_files import resolve_scenario

    low_latency()
    # a bad name, file or robot: one message before the server starts
    resolve_scenario(args.scenario, robot=args.robot)
    if args.method not in METHODS:
        raise ValueError(f"unknown method {args.method!r}; expected one of {sorted(METHODS)}")
    if args.record:
        writable(Path(args.record).parent, "--record")
    from ..viz.app import Viewer

    viewer = Viewer(
        args.scenario,
        args.method,
        host=args.host,
        port=args.port,
        playing=not args.paused,
        urdf=args.urdf,
        cameras=tuple(args.cameras) if args.sensor == "camera" else (),
        robot=args.robot,
    )
    print(f"icf viz: http://{args.host}:{viewer.port} ({args.scenario}, {args.method})", flush=True)
    if args.record:
        path = viewer.record(args.record, args.seconds)
        print(f"recording written: {path}", flush=True)
    return serve(viewer.stop)
