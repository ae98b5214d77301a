"""A viser viewer that runs a planner live: robot, obstacles, cloud, every agent's prediction.

``Viewer(scenario, method)`` starts a viser server and a thread that steps a lockstep run
(``sim.simulate.start_lockstep``) and redraws the scene at most ``rate`` times per second. Scene
nodes are created once and updated in place (one line-segments node holds every agent's
predicted end-effector path), so a long run does not grow the scene or the memory; the real
end-effector trace keeps its last ``TRACE_POINTS`` points.

GUI: scenario and method dropdowns, play / pause / step / reset, speed, sliders for k_cf, v_max
and the number of agents (those three restart the run; a new agent count recompiles the batch),
a checkbox per layer, live metrics and a plot of the best agent's cost over time. GUI events are
printed (``gui: ...``) so scripts and tests can follow them.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
import viser
import viser.uplot

from ..agents.pool import PoolConfig
from ..planners.registry import METHODS, make_planner
from ..sim.simulate import LockstepRun, start_lockstep
from ..world.camera import DepthSensor, cameras_from_names
from ..world.scenarios import SCENARIOS
from ..world.scene import build_world
from ..world.scene_files import resolve_scenario
from .scene import HIDDEN_BY_DEFAULT, LAYERS, SceneLayers, load_urdf_meshes

TRACE_POINTS = 2000


class Viewer:
    """Run ``method`` on ``scenario`` live in a browser (see the module docstring)."""

    def __init__(
        self,
        scenario: str = "static1",
        method: str = "cfp",
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        rate: float = 15.0,
        playing: bool = True,
        agents: int = 12,
        repeat: bool = False,
        urdf: str | Path | None = None,
        cameras: tuple[str, ...] = (),
        robot: str | None = None,
    ):
        self.robot = robot  # an embedded robot's name to pose every scenario for (None: its own)
        # visual meshes of a URDF of the same arm (loaded once; yourdfpy + viser's URDF support)
        self.urdf = None if urdf is None else load_urdf_meshes(urdf)
        # depth cameras (presets) the controllers sense instead of the scene's surface samples
        self.cameras = cameras_from_names(cameras) if cameras else ()
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self.rate = rate
        self.playing = playing
        self.repeat = repeat  # start the run again when it ends (demos, soak tests)
        self.runs = 0
        self.speed = 1.0
        self.lock = threading.RLock()
        self.events: list[str] = []
        self.frames = 0
        self.agent_counts: deque[int] = deque(maxlen=10_000)  # active agents per drawn frame
        self.announced = False
        self.best_costs: deque[tuple[float, float]] = deque(maxlen=600)
        self.trace: deque[np.ndarray] = deque(maxlen=TRACE_POINTS)
        self._stop = threading.Event()
        self._gui(scenario, method, agents)
        self.reset(scenario, method)
        self.thread = threading.Thread(target=self._loop, name="icf-viz", daemon=True)
        self.thread.start()

    # -- GUI ------------------------------------------------------------------------------------
    def _event(self, text: str) -> None:
        self.events.append(text)
        print(f"gui: {text}", flush=True)

    def _gui(self, scenario: str, method: str, agents: int) -> None:
        gui = self.server.gui
        self.g_scenario = gui.add_dropdown(
            "scenario",
            tuple(SCENARIOS) + (() if scenario in SCENARIOS else (scenario,)),  # a scene file
            initial_value=scenario,
        )
        self.g_method = gui.add_dropdown("method", tuple(METHODS), initial_value=method)
        buttons = gui.add_button_group("run", ("Play", "Pause", "Step", "Reset"))
        self.g_speed = gui.add_slider("speed", 0.1, 4.0, 0.1, 1.0)
        self.g_k_cf = gui.add_slider("k_cf", *_slider("k_cf", 0.05, 2.0), 0.05, 0.5)
        self.g_v_max = gui.add_slider("v_max", *_slider("v_max", 0.05, 0.6), 0.05, 0.3)
        self.g_agents = gui.add_slider("agents", 2, 32, 1, agents)
        with gui.add_folder("layers"):
            self.g_layers = {
                name: gui.add_checkbox(name, name not in HIDDEN_BY_DEFAULT)
                for name in LAYERS
                if name != "robot meshes" or self.urdf is not None
            }
        self.g_metrics = gui.add_markdown("starting ...")
        self.g_plot = gui.add_uplot(
            data=(np.zeros(1), np.zeros(1)),
            series=(viser.uplot.Series(label="t [s]"), viser.uplot.Series(label="best cost")),
            title="best agent's cost",
            aspect=2.0,
        )

        @buttons.on_click
        def _(event) -> None:
            value = event.target.value
            self._event(value.lower())
            if value == "Play":
                self.playing = True
            elif value == "Pause":
                self.playing = False
            elif value == "Step":
                self.playing = False
                with self.lock:
                    self.run.step()
                    self._draw()
            else:
                self.reset(self.g_scenario.value, self.g_method.value)

        @self.g_speed.on_update
        def _(_) -> None:
            self.speed = float(self.g_speed.value)
            self._event(f"speed {self.speed:.1f}")

        for handle in (self.g_scenario, self.g_method, self.g_k_cf, self.g_v_max, self.g_agents):

            @handle.on_update
            def _(event) -> None:
                self._event(f"{event.target.label} {event.target.value}")
                self.reset(self.g_scenario.value, self.g_method.value)

        for name, box in self.g_layers.items():

            @box.on_update
            def _(event, name=name) -> None:
                self._event(f"layer {name} {event.target.value}")
                self.layers.set_visible(name, bool(event.target.value))

    # -- run and scene --------------------------------------------------------------------------
    def reset(self, scenario: str, method: str) -> None:
        """(Re)start the run: builds the world and the planner, redraws the static scene."""
        with self.lock:
            old = getattr(self, "run", None)
            if old is not None:
                old.planner.close()
            self.scenario = resolve_scenario(scenario, robot=self.robot)
            self.world = build_world(self.scenario)
            overrides = {"k_cf": float(self.g_k_cf.value), "v_max": float(self.g_v_max.value)}
            pool = PoolConfig(capacity=int(self.g_agents.value))
            planner = make_planner(
                method, self.world, self.scenario, pool=pool, overrides=overrides
            )
            self.method = method
            sensor = None
            if self.cameras:
                sensor = DepthSensor(self.scenario.obstacles, self.cameras)
            self.run: LockstepRun = start_lockstep(
                self.scenario, planner, self.world, sensor=sensor
            )
            self.runs += 1
            self.trace.clear()
            self.best_costs.clear()
            self._build_scene()
            self._draw()

    def _build_scene(self) -> None:
        self.layers = SceneLayers(
            self.server, self.scenario, self.world, self.urdf, cameras=self.cameras
        )
        for name, box in self.g_layers.items():
            self.layers.set_visible(name, bool(box.value))

    def _draw(self) -> None:
        """Move every node to the run's current state (in place, no new nodes)."""
        run, layers = self.run, self.layers
        state = run.state
        ee = layers.show_robot(state.q)
        layers.show_world(float(state.t), run.world.cloud if self.cameras else None)
        self.trace.append(ee)
        layers.show_trace(np.asarray(self.trace))
        info = run.decision.info
        ev = info.get("evaluation")
        if ev is not None:
            active = np.flatnonzero(ev.active)
            best = int(np.flatnonzero(active == info["best"])[0])
            layers.show_agents(ev.ee_pos[active], ev.cost[active], best, ev.cp_pos[active])
            self.best_costs.append((float(state.t), float(info["best_cost"])))
            self.agent_counts.append(len(active))
        if not self.announced:  # for scripts and tests waiting for a complete scene
            self.announced = True
            paths = 0 if ev is None else int(ev.active.sum())
            print(f"viz: frame with robot, cloud and {paths} agent paths", flush=True)
        layers.show_fields(np.asarray(run.decision.params.field))
        latest = getattr(run.planner, "latest", None)
        if latest is not None:
            layers.show_plan(np.asarray(latest.cp_paths))
        self._metrics(ev, info)
        self.frames += 1

    def _metrics(self, ev, info) -> None:
        loop, run = self.run.loop, self.run
        cmd_ms = np.median(loop.iters[-200:]) * 1e3 if loop.iters else 0.0
        lines = [
            f"**{self.scenario.name} / {self.method}** — {loop.reason if run.done else 'running'}",
            f"- time {float(run.state.t):.2f} s, goal error {loop.err_pos:.3f} m",
            f"- clearance {loop.cls[-1]:.3f} m (min {loop.min_cl:.3f})",
            f"- control command {cmd_ms:.3f} ms",
            f"- fallback {'on' if run.decision.fallback else 'off'}",
        ]
        if ev is not None:
            lines.append(f"- agents {int(ev.active.sum())}, best `{info['best_label']}`")
        self.g_metrics.content = "\n".join(lines)
        if len(self.best_costs) > 1:
            data = np.asarray(self.best_costs)
            self.g_plot.data = (data[:, 0], data[:, 1])

    def _loop(self) -> None:
        period = 1.0 / self.rate
        while not self._stop.is_set():
            t0 = time.perf_counter()
            if self.playing and self.run.done and self.repeat:
                self.reset(self.scenario.name, self.method)
            if self.playing and not self.run.done:
                with self.lock:
                    steps = max(1, int(round(self.speed * period / self.run.loop.dt)))
                    for _ in range(steps):
                        if self.run.step():
                            break
                    self._draw()
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))

    # -- recording and notebooks ----------------------------------------------------------------
    def record(self, path: str | Path, seconds: float) -> Path:
        """Play ``seconds`` of robot time into a ``.viser`` recording (viser's scene player)."""
        self.playing = False
        with self.lock:
            serializer = self.server.get_scene_serializer()
            self._play_into(serializer, seconds)
            path = Path(path)
            path.write_bytes(serializer.serialize())
        return path

    def _play_into(self, serializer, seconds: float) -> None:
        dt = self.run.loop.dt
        steps = max(1, int(round(1.0 / (self.rate * dt))))
        end = float(self.run.state.t) + seconds
        while float(self.run.state.t) < end and not self.run.done:
            for _ in range(steps):
                if self.run.step():
                    break
            self._draw()
            serializer.insert_sleep(steps * dt)

    def notebook(self, seconds: float = 5.0, height: int = 500) -> None:
        """Record ``seconds`` of the run and embed viser's player in a Jupyter cell."""
        self.playing = False
        with self.lock:
            serializer = self.server.get_scene_serializer()
            self._play_into(serializer, seconds)
        serializer.show(height=height)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.run.planner.close()
        self.server.stop()


def _slider(name: str, lo: float, hi: float) -> tuple[float, float]:
    """A slider's span for parameter ``name``: the viewer's useful span within the accepted
    range (``PARAM_RANGES``, the same table as ``--set`` and ``make_params``)."""
    from ..control import check_param

    return check_param(name, lo), check_param(name, hi)
