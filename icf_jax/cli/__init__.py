"""The ``icf`` command.

``icf run SCENARIO --method M`` simulates a planner on a scenario (progress bar, metrics table,
``result.json`` with a top-level ``success`` and ``trajectory.npz`` in ``--out``); exit code 0 if
the goal was reached, 1 if the run ended otherwise (collision, stall, timeout), 2 for bad input.
``icf bench table|random|mbm`` runs the benchmark suites (``icf_jax.bench``; resumable, reports in
``--out``). ``icf demo`` prints the embedded Panda's kinematics and times jitted FK + Jacobians.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

from . import bench, demo, replay, run, viz


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="icf", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for command in (run, viz, replay, bench, demo):
        command.add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..robot.source import RobotModelError

    # SIGTERM (a scheduler, `kill`) ends a command as Ctrl-C does: cleanly, results kept
    # (only from the main thread; restored on return, for callers such as tests)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if main_thread else None
    try:
        return int(args.func(args))
    except (RobotModelError, FileNotFoundError, ValueError) as err:
        print(f"icf: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("icf: interrupted (finished runs are kept; a bench resumes where it stopped)",
              file=sys.stderr)  # fmt: skip
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
