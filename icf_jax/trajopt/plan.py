"""Trajectory optimisers as global planners: iterate within a time budget, verify with MuJoCo.

``plan_trajopt`` compiles the method's iteration first (compile time reported apart from the
planning time, like every benchmark here), then iterates from the straight joint-space line until
the trajectory is collision-free or the budget is spent. A candidate whose spheres keep
``margin`` from every obstacle at its waypoints is verified densely: the path is interpolated so
no joint moves more than ``resolution`` [rad] between checks and every state is checked with the
MuJoCo collision pipeline (:class:`~icf_jax.global_planning.validity.SphereValidity`, the same
checker as OMPL's). Only a verified path is ``solved``.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import jax
import numpy as np

from ..global_planning.ompl_plan import PlanResponse
from ..global_planning.validity import SphereValidity
from ..robot.source import RobotSource
from ..world.obstacles import Obstacle
from ..world.primitives import stack_obstacles
from .chomp import chomp_steps, default_optimizer, preconditioner
from .cost import full_path, make_problem, straight_line
from .stomp import stomp_init, stomp_iteration

TRAJOPT = ("stomp", "chomp")


def densify(path: np.ndarray, resolution: float) -> np.ndarray:
    """``path`` (k, n) with states inserted so no joint moves more than ``resolution``."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        m = max(1, int(np.ceil(np.max(np.abs(b - a)) / resolution)))
        s = np.linspace(0.0, 1.0, m + 1)[1:, None]
        out.append(a + s * (b - a))
    return np.concatenate(out)


@functools.lru_cache(maxsize=1)
def _optimizer():
    return default_optimizer()


def plan_trajopt(
    robot: RobotSource,
    obstacles: tuple[Obstacle, ...],
    q_start: np.ndarray,
    q_goal: np.ndarray,
    method: str = "stomp",
    *,
    time_budget: float = 0.5,
    seed: int = 0,
    num_waypoints: int = 48,
    margin: float = 0.005,
    resolution: float = 0.02,
) -> tuple[PlanResponse, dict]:
    """Plan with STOMP or CHOMP; returns the response and ``{"compile_s", "iterations"}``."""
    if method not in TRAJOPT:
        raise ValueError(f"unknown trajectory optimiser {method!r}; expected one of {TRAJOPT}")
    if not time_budget > 0:
        raise ValueError(f"time_budget must be > 0 s, got {time_budget}")
    model = robot.model()
    q_start = np.asarray(q_start, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    problem = make_problem(
        model, stack_obstacles(obstacles), q_start, q_goal, num_waypoints=num_waypoints
    )
    checker = SphereValidity(robot, obstacles, margin)
    checks0 = checker.checks

    def response(status: str, path=None, elapsed: float = 0.0) -> PlanResponse:
        checks = checker.checks - checks0
        rate = checks / elapsed if elapsed > 0 else 0.0
        return PlanResponse(0, status, path, elapsed, checks, rate, method)

    for name, q in (("start", q_start), ("goal", q_goal)):
        if not checker.valid(q):
            return response(f"invalid {name}"), {"compile_s": 0.0, "iterations": 0}

    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
    theta0 = straight_line(problem)
    if method == "stomp":
        state: Any = stomp_init(problem, theta0, seed=seed)

        def iterate(carry):
            new, _, clearance = stomp_iteration(problem, carry)
            return new, new.theta, clearance
    else:
        optimizer, precond = _optimizer(), preconditioner(num_waypoints, model.dtype)
        state = (theta0, optimizer.init(theta0))

        def iterate(carry):
            theta, opt = carry
            theta, opt, _, clearance = chomp_steps(problem, theta, opt, precond, optimizer)
            return (theta, opt), theta, clearance

    t0 = time.perf_counter()
    jax.block_until_ready(iterate(state))  # compile (and discard) one iteration
    compile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    iterations = 0
    theta = theta0
    while True:
        elapsed = time.perf_counter() - t0
        if elapsed > time_budget:
            return response("no path", elapsed=elapsed), {
                "compile_s": compile_s,
                "iterations": iterations,
            }
        state, theta, clearance = iterate(state)
        iterations += 1
        if float(clearance) > margin:
            path = np.asarray(full_path(problem, theta), dtype=float)
            inside = np.all(path >= lo) and np.all(path <= hi)
            if inside and all(checker.valid(q) for q in densify(path, resolution)):
                elapsed = time.perf_counter() - t0
                return response("solved", path, elapsed), {
                    "compile_s": compile_s,
                    "iterations": iterations,
                }
