"""What the subcommands share: argparse types that name a bad value, the output-folder check,
the low-latency CPU settings, the options of commands that take a scenario, and serving a viewer
until Ctrl-C."""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

SCENARIO_HELP = (
    "static1, static2, dynamic1, dynamic2, complex, or a scene file: a MotionBenchMaker / "
    "MoveIt planning scene (sceneNNNN.yaml, its requestNNNN.yaml beside it) or an icf_jax "
    "scenario file (docs/scenarios.md)"
)


def low_latency() -> None:
    """The low-latency CPU settings (``icf_jax.runtime``) for this command; where ``main`` is
    called in a process that has computed with JAX already (a notebook, the tests), that
    process's settings stay."""
    from ..runtime import configure_low_latency

    try:
        configure_low_latency()
    except RuntimeError:
        pass


def integer(lo: int, hi: int | None = None):
    """An argparse type: an integer in [lo, hi] (one line naming the value otherwise)."""
    want = f"an integer >= {lo}" if hi is None else f"an integer in {lo}..{hi}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return v

    return parse


def seconds(hi: float):
    """An argparse type: a finite duration in (0, hi] seconds."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and 0 < v <= hi):
            raise argparse.ArgumentTypeError(f"expected seconds in (0, {hi:g}], got {text!r}")
        return v

    return parse


def writable(folder: str | os.PathLike[str], what: str) -> Path:
    """``folder``, created if needed and checked writable before any work starts (a run's
    result is not lost at the end for a bad ``--out``)."""
    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-check-"):
            pass
    except OSError as err:
        raise ValueError(f"{what} {str(folder)!r}: cannot write there ({err.strerror})") from None
    return path


def serve(stop) -> int:
    """Keep a viser server running until Ctrl-C, then ``stop`` it."""
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        stop()
    return 0


def add_scene_options(p: argparse.ArgumentParser) -> None:
    """--robot, --sensor and --cameras of the commands that run a scenario (run, viz)."""
    p.add_argument(
        "--robot",
        help="an embedded robot to pose the scenario for: panda or ur5e (start and goal "
        "configurations by IK from the scenario's poses; default: the scenario's robot)",
    )
    p.add_argument(
        "--sensor",
        choices=("primitives", "camera"),
        default="primitives",
        help="what the controllers sense: the scene's surface samples (default) or simulated "
        "depth cameras (MuJoCo rays; the judge keeps the true geometry)",
    )
    p.add_argument(
        "--cameras",
        nargs="+",
        default=["front", "left"],
        help="camera presets of --sensor camera: front, left, right, top, back (default: "
        "front left)",
    )


def add_profile_option(p: argparse.ArgumentParser) -> None:
    """--profile of the commands that run ICF (run, bench table)."""
    from ..planners.profile import PROFILES

    p.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default="default",
        help="the system around the paper's equations: this library's (default) or the "
        "paper's as written (paper; docs/planners.md lists the differences)",
    )
