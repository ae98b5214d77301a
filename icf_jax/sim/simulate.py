"""Kinematic simulation of the real robot among (moving) obstacles, judged by MuJoCo.

As in the paper's evaluation, the robot follows the joint command perfectly and knows the
obstacles' positions and velocities (its point cloud is sampled from the true primitives). Each
control period the host loop runs one jitted ``step`` (cloud at t, command, integration), checks
the result is finite, and asks the judge for the exact clearance at the new configuration and
time. A run ends with

- ``success``: end effector within 1 cm and the scenario's orientation tolerance (0.05 rad; none
  for MotionBenchMaker problems, as the field's robometrics evaluator) of the goal pose, no
  collision so far;
- ``collision``: the judge reports a negative clearance (the step and the pair are recorded);
- ``stalled``: in the last 3 s the end effector moved less than 1 mm and its orientation error
  changed by less than 0.002 rad, away from the goal (a local minimum, or stuck at joint limits:
  ``at_joint_limit`` says which);
- ``timeout``: the time limit (60 s by default) passed;
- ``numerical``: the command was not finite (never expected; reported, not hidden).

The method is a planner (``icf_jax.planners``): reactive methods decide once, agent planners
(CFP, ICF) every ``period`` of robot time. Two loop modes run the same code:

- ``lockstep``: robot time only; the planner's decision is applied at once at its period, so
  runs are deterministic (same seed, same trajectory) — for tests and benchmarks;
- ``realtime``: the control loop is paced by the wall clock at the control period in this
  thread; the planner runs in a second thread on the latest state, and its decisions are applied
  when they arrive — the control loop never waits for it. Control iterations that end after
  their deadline are counted (``deadline_misses``).
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._files import atomic_savez, atomic_write_text
from ..agents.rollout import RobotState, initial_state, step_with_command
from ..control import Command, ControlParams
from ..planners.planner import Decision, FixedPlanner, Planner
from ..planners.reactive import reactive_params
from ..robot.kinematics import end_effector_position
from ..robot.so3 import rotation_error
from ..runtime import with_caller_core
from ..world.camera import DepthSensor
from ..world.mujoco_scene import Judge
from ..world.scenarios import Scenario
from ..world.scene import World, build_world

GOAL_POSITION_TOLERANCE = 0.01  # m (the orientation tolerance is the scenario's)
STALL_WINDOW = 3.0  # s
STALL_DISTANCE = 1e-3  # m
STALL_ROTATION = 2e-3  # rad


@dataclasses.dataclass
class RunResult:
    """Outcome and metrics of one simulated run (SI units; times of commands in ms). ``t``,
    ``q``, ``ee_pos`` and ``clearance`` have one row per state reached, the start included."""

    scenario: str
    scenario_source: str | None  # the scene file the scenario was read from, if any
    method: str
    success: bool
    reason: str
    duration: float
    path_length: float
    min_clearance: float
    closest_pair: tuple[str, str]
    iteration_ms_median: float
    iteration_ms_p99: float
    final_position_error: float
    final_rotation_error: float
    at_joint_limit: bool
    steps: int
    t: np.ndarray
    q: np.ndarray
    ee_pos: np.ndarray
    clearance: np.ndarray
    mode: str = "lockstep"
    fallback_steps: int = 0  # control steps with the fallback on
    # control steps whose range-culled neighbour lists overflowed (points ignored; 0 expected)
    overflow_steps: int = 0
    deadline_misses: int | None = None  # realtime mode only
    planner: dict[str, Any] = dataclasses.field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready metrics (no trajectories)."""
        keys = (
            "scenario",
            "scenario_source",
            "method",
            "success",
            "reason",
            "duration",
            "path_length",
            "min_clearance",
            "closest_pair",
            "iteration_ms_median",
            "iteration_ms_p99",
            "final_position_error",
            "final_rotation_error",
            "at_joint_limit",
            "steps",
            "mode",
            "fallback_steps",
            "overflow_steps",
            "deadline_misses",
            "planner",
        )
        out = {k: getattr(self, k) for k in keys}
        out["closest_pair"] = list(self.closest_pair)
        return out

    def save(self, folder: str | Path) -> Path:
        """Write ``result.json`` (metrics, top-level ``success``) and ``trajectory.npz``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        # the trajectory first: a result.json always has its trajectory beside it
        atomic_savez(
            folder / "trajectory.npz", t=self.t, q=self.q, ee_pos=self.ee_pos,
            clearance=self.clearance,
        )  # fmt: skip
        return atomic_write_text(
            folder / "result.json", json.dumps(self.summary(), indent=2) + "\n"
        )


def _step_with_command(params: ControlParams, state: RobotState, world: World):
    new, cmd = step_with_command(params, state, world)
    return new, cmd, jnp.linalg.norm(rotation_error(world.goal_rot, cmd.ee_rot))


_jit_step = jax.jit(_step_with_command)


class RunRecorder:
    """Per-run bookkeeping shared by both loop modes (judge, records, end conditions)."""

    def __init__(self, scenario: Scenario, world: World, dt: float):
        self.scenario, self.world, self.dt = scenario, world, dt
        self.judge = Judge(scenario.robot, scenario.obstacles)
        start = self.judge.clearance(scenario.q_start, 0.0)
        self.ts, self.qs = [0.0], [np.asarray(scenario.q_start, dtype=np.float64)]
        self.ees: list[np.ndarray] = []
        self.rots: list[float] = []
        self.cls = [start.distance]
        self.iters: list[float] = []
        self.min_cl, self.pair = start.distance, (start.robot_geom, start.obstacle)
        self.reason, self.err_pos, self.err_rot = "timeout", np.inf, np.inf
        self.stall_steps = int(round(STALL_WINDOW / dt))
        self.rotation_tolerance = scenario.rotation_tolerance
        self.fallback_steps = 0
        self.overflow_steps = 0

    def record_step(
        self, k: int, new_state: RobotState, cmd: Command, rot: Any, fallback: bool
    ) -> bool:
        """:meth:`record` for a step of the jitted loop: the state reached and its command."""
        return self.record(
            k, new_state.q, float(new_state.t), cmd.ee_pos, rot, fallback, int(cmd.overflow)
        )

    def record(
        self,
        k: int,
        q: Any,
        t: float,
        ee_pos: Any,
        rot: Any,
        fallback: bool,
        overflow: int = 0,
    ) -> bool:
        """Check and record step ``k``: ``q`` the configuration reached at time ``t`` [s],
        ``ee_pos`` the end effector the command saw, ``rot`` its orientation error [rad],
        ``overflow`` culled candidates that did not fit; True when the run ends."""
        q_new = np.asarray(q, dtype=np.float64)
        ee = np.asarray(ee_pos, dtype=np.float64)  # pose at the state this command saw
        self.ees.append(ee)
        self.rots.append(float(rot))
        self.fallback_steps += int(fallback)
        self.overflow_steps += int(overflow > 0)
        self.err_pos = float(np.linalg.norm(ee - self.scenario.goal_pos))
        self.err_rot = float(rot)
        if self.err_pos < GOAL_POSITION_TOLERANCE and self.err_rot < self.rotation_tolerance:
            self.reason = "success"
            return True
        if not np.all(np.isfinite(q_new)):
            self.reason = "numerical"
            return True
        c = self.judge.clearance(q_new, t)
        self.ts.append(t)
        self.qs.append(q_new)
        self.cls.append(c.distance)
        if c.distance < self.min_cl:
            self.min_cl, self.pair = c.distance, (c.robot_geom, c.obstacle)
        if c.colliding:
            self.reason = "collision"
            return True
        s = self.stall_steps
        if (
            k >= s
            and np.linalg.norm(ee - self.ees[-s]) < STALL_DISTANCE
            and abs(self.rots[-1] - self.rots[-s]) < STALL_ROTATION
        ):
            self.reason = "stalled"
            return True
        return False

    def result(self, method: str, mode: str, planner: dict, misses: int | None) -> RunResult:
        model = self.world.model
        if len(self.ees) < len(self.ts):  # the run ended at a state no command started from
            q_last = jnp.asarray(self.qs[-1], model.dtype)
            self.ees.append(np.asarray(end_effector_position(model, q_last), np.float64))
        q_arr = np.array(self.qs)
        ee_arr = np.array(self.ees) if self.ees else np.zeros((0, 3))
        margin = 0.02
        lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
        at_limit = bool(np.any((q_arr[-1] - lo < margin) | (hi - q_arr[-1] < margin)))
        iters_ms = np.array(self.iters) * 1e3 if self.iters else np.zeros(1)
        return RunResult(
            scenario=self.scenario.name,
            scenario_source=self.scenario.source,
            method=method,
            success=self.reason == "success",
            reason=self.reason,
            duration=float(self.ts[-1]),
            path_length=float(np.sum(np.linalg.norm(np.diff(ee_arr, axis=0), axis=1))),
            min_clearance=float(self.min_cl),
            closest_pair=self.pair,
            iteration_ms_median=float(np.median(iters_ms)),
            iteration_ms_p99=float(np.percentile(iters_ms, 99)),
            final_position_error=self.err_pos,
            final_rotation_error=self.err_rot,
            at_joint_limit=at_limit,
            steps=len(self.iters),
            t=np.array(self.ts),
            q=q_arr,
            ee_pos=ee_arr,
            clearance=np.array(self.cls),
            mode=mode,
            fallback_steps=self.fallback_steps,
            overflow_steps=self.overflow_steps,
            deadline_misses=misses,
            planner=planner,
        )


MODES = ("lockstep", "realtime")


def simulate(
    scenario: Scenario,
    method: str = "cf",
    params: ControlParams | None = None,
    *,
    planner: Planner | None = None,
    mode: str = "lockstep",
    spacing: float = 0.03,
    fallback: bool = False,
    progress: bool = False,
    world: World | None = None,
    sensor: DepthSensor | None = None,
) -> RunResult:
    """Run a method on ``scenario`` until success, collision, stall or the time limit.

    ``method`` names a reactive method (``params`` may replace its defaults); ``planner`` gives
    any planner instead (its ``name`` is reported). ``mode`` is ``lockstep`` or ``realtime``.
    ``sensor``: the controllers (the real robot's and the agents') sense its frames, at its
    rate, instead of the scene's surface samples (lockstep only); the judge keeps the true
    geometry.
    """
    if mode not in MODES:
        raise ValueError(f"unknown loop mode {mode!r}; expected one of {MODES}")
    if sensor is not None and mode != "lockstep":
        raise ValueError("a sensor runs in lockstep mode only")
    world = world if world is not None else build_world(scenario, spacing)
    if sensor is not None:
        world = sensor.sensed(world, 0.0)
        if planner is not None:
            planner.sense(world)
    model = world.model
    if planner is None:
        if params is None:
            params = reactive_params(world, scenario.q_start, method)
        planner = FixedPlanner(params.method, params)
    state = initial_state(model, scenario.q_start, fallback)
    try:
        return _simulate(scenario, planner, state, world, mode, fallback, progress, sensor)
    finally:
        planner.close()


def _simulate(scenario, planner, state, world, mode, fallback, progress, sensor) -> RunResult:
    model = world.model
    decision = planner.start(state)
    params = decision.params
    state = state.replace(fallback=jnp.asarray(float(decision.fallback or fallback), model.dtype))
    dt = float(params.dt)
    n_steps = int(round(scenario.time_limit / dt))
    loop = RunRecorder(scenario, world, dt)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, desc=f"{scenario.name} {planner.name}", unit="step", leave=False)
    jax.block_until_ready(_jit_step(params, state, world))  # compile outside the timing
    misses: int | None = None
    try:
        if mode == "lockstep":
            _lockstep(loop, planner, params, state, world, n_steps, bar, sensor)
        else:
            misses = _realtime(loop, planner, params, state, world, n_steps, bar)
    except KeyboardInterrupt:  # Ctrl-C / SIGTERM: the run so far is the result
        loop.reason = "interrupted"
    if bar is not None:
        bar.close()
    return loop.result(planner.name, mode, planner.summary(), misses)


def _apply(state: RobotState, decision: Decision) -> tuple[ControlParams, RobotState]:
    fb = jnp.asarray(float(decision.fallback), state.q.dtype)
    return decision.params, state.replace(fallback=fb)


class LockstepRun:
    """A lockstep run advanced one control period at a time (``simulate`` and the viewer).

    ``step()`` applies the planner's decision when one is due, runs the jitted step, asks the
    judge, and returns True once the run has ended; ``result()`` gives the ``RunResult``. The
    latest command and decision are kept for display.
    """

    def __init__(
        self,
        loop: RunRecorder,
        planner: Planner,
        decision: Decision,
        state,
        world,
        n_steps,
        sensor: DepthSensor | None = None,
    ):
        self.loop, self.planner, self.world, self.n_steps = loop, planner, world, n_steps
        self.sensor = sensor  # a new frame every 1 / rate s (the first one is in ``world``)
        self.frame_every = (
            0 if sensor is None else max(1, int(round(1.0 / (sensor.rate * loop.dt))))
        )
        self.params, self.state = decision.params, state
        self.decision = decision
        self.every = int(round(planner.period / loop.dt)) if np.isfinite(planner.period) else 0
        self.k = 0
        self.done = False
        self.cmd = None

    def step(self) -> bool:
        if self.done:
            return True
        k = self.k
        if self.frame_every and k and k % self.frame_every == 0:
            assert self.sensor is not None
            self.world = self.sensor.sensed(self.world, k * self.loop.dt)
            self.planner.sense(self.world)
        if self.every and k and k % self.every == 0:
            self.decision = self.planner.update(self.state)
            self.params, self.state = _apply(self.state, self.decision)
        with_caller_core()  # XLA's worker on this thread's core (runtime.with_caller_core)
        t0 = time.perf_counter()
        new_state, cmd, rot = jax.block_until_ready(_jit_step(self.params, self.state, self.world))
        self.loop.iters.append(time.perf_counter() - t0)
        self.cmd = cmd
        self.done = self.loop.record_step(k, new_state, cmd, rot, bool(self.state.fallback > 0.5))
        if not self.done:
            self.state = new_state
        self.k += 1
        self.done = self.done or self.k >= self.n_steps
        return self.done


def start_lockstep(
    scenario: Scenario,
    planner: Planner,
    world: World,
    fallback: bool = False,
    sensor: DepthSensor | None = None,
) -> LockstepRun:
    """Start ``planner`` on ``scenario`` and return the run, ready to ``step()`` (sensing
    ``sensor``'s frames if given, as :func:`simulate`)."""
    if sensor is not None:
        world = sensor.sensed(world, 0.0)
        planner.sense(world)
    model = world.model
    state = initial_state(model, scenario.q_start, fallback)
    decision = planner.start(state)
    state = state.replace(fallback=jnp.asarray(float(decision.fallback or fallback), model.dtype))
    dt = float(decision.params.dt)
    jax.block_until_ready(_jit_step(decision.params, state, world))  # compile before timing
    loop = RunRecorder(scenario, world, dt)
    steps = int(round(scenario.time_limit / dt))
    return LockstepRun(loop, planner, decision, state, world, steps, sensor)


def _lockstep(
    loop: RunRecorder, planner: Planner, params, state, world, n_steps, bar, sensor=None
) -> None:
    decision = Decision(params, bool(state.fallback > 0.5))
    run = LockstepRun(loop, planner, decision, state, world, n_steps, sensor)
    while not run.step():
        if bar is not None and run.k % 50 == 0:
            bar.update(50)
            bar.set_postfix(err=f"{loop.err_pos:.3f}", clear=f"{loop.cls[-1]:.3f}")


def _realtime(loop: RunRecorder, planner: Planner, params, state, world, n_steps, bar) -> int:
    latest = {"state": state, "decision": None}
    lock = threading.Lock()
    done = threading.Event()
    errors: list[BaseException] = []

    def agents():
        try:
            while not done.is_set():
                with lock:
                    s = latest["state"]
                d = planner.update(s)
                with lock:
                    latest["decision"] = d
        except BaseException as err:  # reported by the control loop
            errors.append(err)
            done.set()

    worker = None
    if np.isfinite(planner.period):
        worker = threading.Thread(target=agents, name="icf-agents", daemon=True)
        worker.start()
    misses = 0
    start = time.perf_counter()
    try:
        for k in range(n_steps):
            if errors:
                raise RuntimeError("the agent thread failed") from errors[0]
            with lock:
                decision, latest["decision"] = latest["decision"], None
            if decision is not None:
                params, state = _apply(state, decision)
            with_caller_core()
            t0 = time.perf_counter()
            new_state, cmd, rot = jax.block_until_ready(_jit_step(params, state, world))
            loop.iters.append(time.perf_counter() - t0)
            if loop.record_step(k, new_state, cmd, rot, bool(state.fallback > 0.5)):
                break
            state = new_state
            with lock:
                latest["state"] = state
            deadline = start + (k + 1) * loop.dt
            now = time.perf_counter()
            if now > deadline:
                misses += 1
            else:
                time.sleep(deadline - now)
            if bar is not None and k % 50 == 0:
                bar.update(50)
    finally:
        done.set()
        if worker is not None:
            worker.join(timeout=30)
    return misses
