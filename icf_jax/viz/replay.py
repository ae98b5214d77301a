"""Show what was computed elsewhere: a recorded run, or a batch of agents built by hand.

``RunReplay(result)`` serves a :class:`~icf_jax.sim.simulate.RunResult` (or the folder ``icf run
--out`` wrote) with a time slider and play/pause; ``show_agents(scenario, ee_paths, cost)`` draws
an agent batch (e.g. ``predict_batch`` output from a notebook) at its start pose. Both use the
live viewer's :class:`~.scene.SceneLayers`, so they look the same, and both can be saved as a
``.viser`` recording or embedded in a Jupyter cell (viser's scene player).
"""

from __future__ import annotations

import json
import os
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import viser

from ..sim.simulate import RunResult
from ..world.scenarios import Scenario, load_scenario
from ..world.scene import build_world
from ..world.scene_files import resolve_scenario
from .scene import SceneLayers, load_urdf_meshes


def load_run(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """``result.json`` and ``trajectory.npz`` of an ``icf run --out`` folder as one dict."""
    folder = Path(folder)
    summary_path, traj_path = folder / "result.json", folder / "trajectory.npz"
    for p in (summary_path, traj_path):
        if not p.exists():
            raise FileNotFoundError(f"{p} not found: not an `icf run --out` folder")
    try:
        out = json.loads(summary_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{summary_path}: damaged, not JSON ({err})") from None
    missing = [k for k in RUN_KEYS if not isinstance(out, dict) or k not in out]
    if missing:
        raise ValueError(f"{summary_path}: not an `icf run` result (missing {missing})")
    try:
        with np.load(traj_path, allow_pickle=False) as traj:
            arrays = {k: np.asarray(traj[k], dtype=float) for k in ("t", "q", "ee_pos")}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"{traj_path}: damaged or not a trajectory ({err})") from None
    n = len(arrays["t"])
    if n == 0 or any(len(a) != n for a in arrays.values()) or arrays["q"].ndim != 2:
        shapes = {k: a.shape for k, a in arrays.items()}
        raise ValueError(f"{traj_path}: inconsistent trajectory arrays {shapes}")
    out.update(arrays)
    return out


RUN_KEYS = ("scenario", "method", "reason")  # what a replay needs of result.json


def _as_run(run: RunResult | str | os.PathLike[str] | dict[str, Any]) -> dict[str, Any]:
    if isinstance(run, RunResult):
        return {"scenario": run.scenario, "scenario_source": run.scenario_source,
                "method": run.method, "t": run.t, "q": run.q, "ee_pos": run.ee_pos,
                "reason": run.reason}  # fmt: skip
    if isinstance(run, dict):
        return run
    return load_run(run)


class RunReplay:
    """A recorded run in the browser: robot, obstacles and trace at a chosen time."""

    def __init__(
        self,
        run: RunResult | str | os.PathLike[str] | dict[str, Any],
        scenario: Scenario | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        urdf: str | os.PathLike[str] | None = None,
    ):
        self.run = _as_run(run)
        self.t = np.asarray(self.run["t"], dtype=float)
        self.q = np.asarray(self.run["q"])
        self.ee = np.asarray(self.run["ee_pos"])
        if not (len(self.t) == len(self.q) == len(self.ee)) or len(self.t) == 0:
            raise ValueError(
                f"a run needs t, q, ee_pos of one length > 0, got {len(self.t)}, "
                f"{len(self.q)}, {len(self.ee)}"
            )
        source = self.run.get("scenario_source") or self.run["scenario"]
        self.scenario = scenario or resolve_scenario(source)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        meshes = None if urdf is None else load_urdf_meshes(urdf)
        self.layers = SceneLayers(self.server, self.scenario, build_world(self.scenario), meshes)
        for name in ("agents", "agent control points", "plan", "field vectors"):
            self.layers.set_visible(name, False)  # not recorded in a RunResult
        gui = self.server.gui
        gui.add_markdown(
            f"**{self.scenario.name} / {self.run['method']}** — {self.run.get('reason', '')}"
        )
        self.g_time = gui.add_slider("time [s]", 0.0, float(self.t[-1]), 0.01, 0.0)
        self.g_play = gui.add_button_group("replay", ("Play", "Pause"))
        self.playing = False
        self._stop = threading.Event()

        @self.g_time.on_update
        def _(_) -> None:
            self.show(float(self.g_time.value))

        @self.g_play.on_click
        def _(event) -> None:
            self.playing = event.target.value == "Play"

        self.show(0.0)
        self.thread = threading.Thread(target=self._loop, name="icf-replay", daemon=True)
        self.thread.start()

    def index(self, t: float) -> int:
        """Index of the last recorded sample at or before ``t`` [s]."""
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))

    def show(self, t: float) -> None:
        """The scene at time ``t`` [s]: robot, obstacles, cloud, and the trace up to ``t``."""
        i = self.index(t)
        self.layers.show_robot(self.q[i])
        self.layers.show_world(float(self.t[i]))
        step = max(1, (i + 1) // 2000)  # a bounded trace
        self.layers.show_trace(self.ee[: i + 1 : step])
        self.shown = i

    def _loop(self, rate: float = 15.0) -> None:
        while not self._stop.is_set():
            if self.playing:
                t = float(self.g_time.value) + 1.0 / rate
                if t >= self.t[-1]:
                    t, self.playing = float(self.t[-1]), False
                self.g_time.value = t  # type: ignore[misc]  # viser: settable; calls show()
            time.sleep(1.0 / rate)

    def _serialize(self, rate: float):
        self.playing = False
        serializer = self.server.get_scene_serializer()
        for t in np.arange(0.0, self.t[-1] + 1e-9, 1.0 / rate):
            self.show(float(t))
            serializer.insert_sleep(1.0 / rate)
        return serializer

    def record(self, path: str | os.PathLike[str], rate: float = 15.0) -> Path:
        """The whole run as a ``.viser`` recording at ``rate`` frames per second."""
        path = Path(path)
        path.write_bytes(self._serialize(rate).serialize())
        return path

    def notebook(self, rate: float = 15.0, height: int = 500) -> None:
        """Embed the whole run in a Jupyter cell (viser's scene player)."""
        self._serialize(rate).show(height=height)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.server.stop()


def show_agents(
    scenario: Scenario | str,
    ee_paths: np.ndarray,
    cost: np.ndarray | None = None,
    *,
    q: np.ndarray | None = None,
    t: float = 0.0,
    cp_paths: np.ndarray | None = None,
    field: np.ndarray | None = None,
    server: viser.ViserServer | None = None,
    port: int = 8080,
) -> viser.ViserServer:
    """Draw an agent batch: predicted end-effector paths (A, T, 3) coloured by ``cost`` (A,;
    default: all equal), the cheapest in red, optional control-point paths (A, T, k, 3) and one
    agent's field vectors (k1, obstacles, 3), with the robot at ``q`` (default: the scenario's
    start) and the obstacles at time ``t``. Returns the server (``server.stop()`` to end)."""
    scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
    ee_paths = np.asarray(ee_paths)
    if ee_paths.ndim != 3 or ee_paths.shape[-1] != 3 or ee_paths.shape[1] < 2:
        raise ValueError(f"ee_paths must be (agents, T >= 2, 3), got shape {ee_paths.shape}")
    cost = np.zeros(len(ee_paths)) if cost is None else np.asarray(cost, dtype=float)
    if cost.shape != (len(ee_paths),):
        raise ValueError(f"cost must be ({len(ee_paths)},), got shape {cost.shape}")
    server = server or viser.ViserServer(port=port, verbose=False)
    layers = SceneLayers(server, scenario, build_world(scenario))
    layers.show_robot(scenario.q_start if q is None else np.asarray(q))
    layers.show_world(t)
    finite = np.where(np.isfinite(cost), cost, np.inf)
    layers.show_agents(ee_paths, cost, int(np.argmin(finite)), cp_paths)
    if cp_paths is not None:
        layers.set_visible("agent control points", True)
    if field is not None:
        layers.show_fields(field)
    for name in ("trace", "plan"):
        layers.set_visible(name, False)
    return server


def embed(server: viser.ViserServer, height: int = 500) -> None:
    """The server's current scene (e.g. from :func:`show_agents`) in a Jupyter cell: a snapshot
    played by viser's scene player, no live connection needed."""
    server.get_scene_serializer().show(height=height)
