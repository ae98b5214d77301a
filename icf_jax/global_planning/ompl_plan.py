"""One joint-space plan with OMPL (PRM, RRT*, RRTConnect), run inside the worker process.

The state space is the arm's joint box; validity is :class:`SphereValidity` (collision spheres
against the obstacles, frozen at their positions at the request time; :class:`MapValidity`
against a sensed distance map in runs with cameras) with a coarse checking
resolution (a fraction of the space's extent, OMPL's convention). The solution is interpolated to
exactly ``num_states`` states so the extraction has one static shape. RRT* spends its whole time
budget improving the path; PRM and RRTConnect return at their first solution.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..robot.source import RobotSource
from ..world.obstacles import Obstacle
from . import native
from .validity import MapSnapshot, MapValidity, SphereValidity

PLANNERS = ("prm", "rrtstar", "rrtconnect")


# Validity checking resolution, a fraction of the joint space's maximum extent (OMPL's convention).
# OMPL's default 0.01 is 0.13 rad for the Panda (extent 13 rad): the hand moves up to ~10 cm
# between two checks, more than static2's 4 cm wall, and 3 of 20 RRTConnect plans there passed
# through its top bar (up to 7 mm deep; 0 of 19 at 0.002, measured 2026-12-15 by checking each
# plan at 50 states per segment with the judge). At 0.002 (0.026 rad) a collision sphere moves
# at most 2.7 cm between checks, less than twice its margin-inflated radius (tested), so no
# surface fits between two checks; plans take 2-9x longer (docs/benchmarks.md).
RESOLUTION = 0.002


@dataclasses.dataclass(frozen=True)
class PlanRequest:
    """What the worker needs for one plan (picklable; obstacles static at their positions)."""

    robot: RobotSource
    obstacles: tuple[Obstacle, ...]
    q_start: tuple[float, ...]
    q_goal: tuple[float, ...]
    planner: str = "prm"
    time_budget: float = 1.0  # s of planning
    resolution: float = RESOLUTION  # validity checking resolution, fraction of the space extent
    num_states: int = 32
    margin: float = 0.005  # m of clearance a valid state keeps
    simplify: float = 0.05  # s of path simplification after solving (0: none)
    request_id: int = 0
    # a sensed distance map (NumPy values): validity against it instead of ``obstacles``
    sensed: MapSnapshot | None = None

    def __post_init__(self):
        if self.planner not in PLANNERS:
            raise ValueError(f"unknown global planner {self.planner!r}; expected one of {PLANNERS}")
        if not self.time_budget > 0 or not 0 < self.resolution < 1 or self.num_states < 2:
            raise ValueError(
                f"bad plan request: time_budget={self.time_budget} (> 0), resolution="
                f"{self.resolution} (in (0, 1)), num_states={self.num_states} (>= 2)"
            )


@dataclasses.dataclass
class PlanResponse:
    request_id: int
    status: str  # "solved", "no path", "invalid start", "invalid goal", "timeout", "crashed"
    path: np.ndarray | None  # (num_states, num_joints) [rad]
    planning_time: float  # s
    checks: int  # validity checks
    checks_per_s: float
    planner: str

    @property
    def solved(self) -> bool:
        return self.status == "solved"


def obstacles_at(obstacles, t: float) -> tuple[Obstacle, ...]:
    """Static copies of ``obstacles`` at their positions at time ``t`` (a planning snapshot)."""
    from ..world.obstacles import Motion

    return tuple(
        dataclasses.replace(ob, pos=tuple(float(x) for x in ob.position_at(t)), motion=Motion())
        for ob in obstacles
    )


_CHECKERS: dict[tuple, SphereValidity] = {}


def plan(request: PlanRequest) -> PlanResponse:
    """Solve one request (blocking; holds the GIL, hence the worker process)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_WARN)
    checker: SphereValidity | MapValidity
    if request.sensed is not None:  # a new map with every sensor frame: nothing to cache
        checker = MapValidity(request.robot, request.sensed, request.margin)
    else:
        key = (request.robot, request.obstacles, request.margin)
        cached = _CHECKERS.get(key)
        if cached is None:
            _CHECKERS.clear()
            cached = _CHECKERS[key] = SphereValidity(
                request.robot, request.obstacles, request.margin
            )
        checker = cached
    checks0 = checker.checks
    n = len(request.q_start)
    lo, hi = checker.mj.jnt_range[:n, 0], checker.mj.jnt_range[:n, 1]

    def response(status, path=None, elapsed=0.0):
        checks = checker.checks - checks0
        return PlanResponse(
            request.request_id,
            status,
            path,
            elapsed,
            checks,
            checks / elapsed if elapsed > 0 else 0.0,
            request.planner,
        )

    ends = {}
    for name, value in (("start", request.q_start), ("goal", request.q_goal)):
        raw = np.asarray(value, dtype=float)
        if np.any(raw < lo - 1e-5) or np.any(raw > hi + 1e-5):
            return response(f"invalid {name} (outside the joint limits)")
        q = np.clip(raw, lo, hi)  # float32 round-off at a limit is not a reason to fail
        if not checker.valid(q):
            return response(f"invalid {name}")
        ends[name] = q
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    si = setup.getSpaceInformation()
    si.setStateValidityCheckingResolution(request.resolution)
    fast = checker.native
    if fast is not None:  # states and whole motions in C: one call per motion
        extent = float(np.linalg.norm(hi - lo))  # RealVectorStateSpace.getMaximumExtent
        segment = request.resolution * extent  # OMPL's longest valid segment
        fast.set_segment(segment, native.max_segments(extent, segment))

        def valid(state) -> bool:
            return fast.valid_values(state[0:n])

        motions = _motion_validator(ob)(si, fast, n)
        si.setMotionValidator(motions)
    else:
        buf = np.empty(n)

        def valid(state) -> bool:
            for i in range(n):
                buf[i] = state[i]
            return checker.valid(buf)

    setup.setStateValidityChecker(valid)
    start, goal = space.allocState(), space.allocState()
    for i in range(n):
        start[i], goal[i] = float(ends["start"][i]), float(ends["goal"][i])
    setup.setStartAndGoalStates(start, goal)
    planner = {"prm": og.PRM, "rrtstar": og.RRTstar, "rrtconnect": og.RRTConnect}[request.planner]
    setup.setPlanner(planner(si))
    t0 = time.perf_counter()
    status = setup.solve(request.time_budget)
    if not setup.haveExactSolutionPath():
        return response("no path", elapsed=time.perf_counter() - t0)
    del status
    if request.simplify > 0:
        setup.simplifySolution(request.simplify)
    path = setup.getSolutionPath()
    raw = np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
    states = resample(raw, request.num_states)
    return response("solved", states, time.perf_counter() - t0)


_MOTIONS: list[type] = []


def _motion_validator(ob) -> type:
    """An ``ob.MotionValidator`` subclass whose ``checkMotion`` is one call of the compiled
    checker (made once: OMPL is imported only inside :func:`plan`)."""
    if not _MOTIONS:

        class CompiledMotions(ob.MotionValidator):
            def __init__(self, si, checker: native.SphereChecker, n: int) -> None:
                super().__init__(si)
                self._motion, self._n = checker.motion_values, n

            def checkMotion(self, s1, s2) -> bool:  # noqa: N802  (OMPL's name)
                n = self._n
                return self._motion(s1[0:n], s2[0:n])

        _MOTIONS.append(CompiledMotions)
    return _MOTIONS[0]


def resample(path: np.ndarray, num_states: int) -> np.ndarray:
    """``num_states`` states at equal joint-space arc length along a piecewise-linear path."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(path[:1], num_states, axis=0)
    target = np.linspace(0.0, s[-1], num_states)
    return np.stack([np.interp(target, s, path[:, i]) for i in range(path.shape[1])], axis=1)
