"""``icf run SCENARIO``: simulate a planner on a scenario (progress bar, metrics table,
``result.json`` with a top-level ``success`` and ``trajectory.npz`` in ``--out``); exit code 0 if
the goal was reached, 1 if the run ended otherwise, 2 for bad input."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .common import (
    SCENARIO_HELP,
    add_profile_option,
    add_scene_options,
    integer,
    low_latency,
    seconds,
    writable,
)


def add(sub) -> None:
    run = sub.add_parser("run", help="simulate a planner on a scenario")
    run.add_argument("scenario", help=SCENARIO_HELP)
    run.add_argument(
        "--urdf",
        help="robot URDF of a MotionBenchMaker scene (default: panda_mbm/panda_spherized.urdf "
        "beside the scene's folder or above it)",
    )
    run.add_argument("--request", help="request file of a MotionBenchMaker scene")
    run.add_argument(
        "--method",
        default="cf",
        help="apf, cf, cf-fixed, cfp, icf-prm, icf-rrtstar, icf-rrtconnect; or a global planner "
        "alone (static scenes): prm, rrtstar, rrtconnect (default: cf)",
    )
    run.add_argument(
        "--budget",
        type=seconds(3600),
        default=5.0,
        help="planning time of a global planner alone [s]",
    )
    run.add_argument(
        "--mode",
        default="lockstep",
        help="lockstep (simulated time, deterministic; default) or realtime (wall clock)",
    )
    run.add_argument("--seed", type=integer(0), default=0, help="seed of the random heuristics")
    run.add_argument("--out", help="output folder (default: out/SCENARIO-METHOD)")
    run.add_argument(
        "--goal",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="replace the goal position [m] (orientation kept)",
    )
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a controller parameter, e.g. --set v_max=0.2",
    )
    run.add_argument(
        "--refine",
        type=integer(0, 1000),
        default=0,
        metavar="N",
        help="agent planners: N optax steps on the best agent's field vectors each cycle",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    add_scene_options(run)
    add_profile_option(run)


def _parse_overrides(items: Sequence[str]) -> dict[str, float]:
    from ..control import check_param

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        try:
            float(value)
        except ValueError:
            raise ValueError(f"--set {name}: {value!r} is not a number") from None
        out[name] = check_param(name, value)
    return out


def _check_goal(scenario, goal):
    """Replace the goal position, after checking IK can reach it with the goal orientation."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from ..robot.ik import solve_ik

    goal = np.asarray(goal, dtype=np.float64)
    if not np.all(np.isfinite(goal)):
        raise ValueError(f"--goal {goal.tolist()} must be finite [m]")
    model = scenario.robot.model()
    seeds = np.asarray(scenario.q_start) + np.random.default_rng(0).normal(0, 0.5, (16, 7))
    seeds[0] = scenario.q_start
    res = jax.vmap(solve_ik, in_axes=(None, None, None, 0))(
        model,
        jnp.asarray(goal, model.dtype),
        jnp.asarray(scenario.goal_rot, model.dtype),
        jnp.asarray(seeds, model.dtype),
    )
    best = int(np.argmin(np.asarray(res.position_error) + np.asarray(res.rotation_error)))
    if res.position_error[best] > 0.005 or res.rotation_error[best] > 0.02:
        raise ValueError(
            f"goal {goal.tolist()} is outside the workspace of '{model.name}' with the goal "
            f"orientation (best IK residual {float(res.position_error[best]):.3f} m, "
            f"{float(res.rotation_error[best]):.3f} rad)"
        )
    return dataclasses.replace(scenario, goal_pos=goal, q_goal=np.asarray(res.q[best], float))


def _run(args: argparse.Namespace) -> int:
    low_latency()

    from ..planners.registry import GLOBAL_METHODS, METHODS, make_planner
    from ..sim.open_loop import simulate_global
    from ..sim.simulate import MODES, simulate
    from ..world.scene import build_world
    from ..world.scene_files import resolve_scenario

    if args.method not in METHODS and args.method not in GLOBAL_METHODS:
        known = sorted(METHODS) + sorted(GLOBAL_METHODS)
        raise ValueError(f"unknown method {args.method!r}; expected one of {known}")
    if args.mode not in MODES:
        raise ValueError(f"unknown --mode {args.mode!r}; expected one of {MODES}")
    scenario = resolve_scenario(
        args.scenario, urdf=args.urdf, request=args.request, robot=args.robot
    )
    overrides = _parse_overrides(args.set)
    if args.goal is not None:
        scenario = _check_goal(scenario, args.goal)
    name = scenario.name.replace("/", "-")
    out = writable(args.out or Path("out") / f"{name}-{args.method}", "--out")
    if args.method in GLOBAL_METHODS:
        if args.sensor != "primitives":
            raise ValueError(f"--sensor {args.sensor} applies to the controllers, not to the "
                             f"global planner {args.method!r} alone")  # fmt: skip
        if overrides:
            raise ValueError(f"--set does not apply to the global planner {args.method!r}")
        result = simulate_global(scenario, args.method, time_budget=args.budget, seed=args.seed)
    else:
        world = build_world(scenario)
        planner = make_planner(
            args.method,
            world,
            scenario,
            seed=args.seed,
            mode=args.mode,
            overrides=overrides,
            refine=args.refine,
            profile_name=args.profile,
        )
        sensor = None
        if args.sensor == "camera":
            from ..world.camera import DepthSensor, cameras_from_names

            cameras = cameras_from_names(args.cameras)
            sensor = DepthSensor(scenario.obstacles, cameras, seed=args.seed)
        result = simulate(
            scenario,
            planner=planner,
            world=world,
            mode=args.mode,
            progress=not args.quiet,
            sensor=sensor,
        )
    path = result.save(out)
    rows = [
        ("scenario", scenario.name),
        ("method", args.method),
        ("success", result.success),
        ("end", result.reason),
        ("duration [s]", f"{result.duration:.2f}"),
        ("path length [m]", f"{result.path_length:.3f}"),
        ("min clearance [m]", f"{result.min_clearance:.4f} ({' / '.join(result.closest_pair)})"),
        (
            "final error",
            f"{result.final_position_error:.4f} m, {result.final_rotation_error:.4f} rad",
        ),
        (
            "iteration time [ms]",
            f"median {result.iteration_ms_median:.3f}, p99 {result.iteration_ms_p99:.3f}",
        ),
        ("at joint limit", result.at_joint_limit),
        ("loop", result.mode),
    ]
    if result.deadline_misses is not None:
        rows.append(("deadline misses", f"{result.deadline_misses} of {result.steps} steps"))
    if result.mode == "open-loop":
        p = result.planner
        rows += [
            ("global plan", f"{p['plan_status']} in {p['planning_time_s']:.3f} s (*)"),
            ("validity checks", f"{p['validity_checks']} ({p['checks_per_s']:,.0f}/s)"),
        ]
    elif result.planner:
        p = result.planner
        rows += [
            ("fallback steps", result.fallback_steps),
            (
                "agents",
                f"{p['cycles']} cycles, {p['agents_created']} created, "
                f"{p['agents_deleted']} deleted (deviation), {p['agents_evicted']} evicted, "
                f"{p['best_switches']} best switches",
            ),
            ("agent cycle [ms]", f"median {p['cycle_ms_median']:.1f}, max {p['cycle_ms_max']:.1f}"),
        ]
        if "plan_requests" in p:
            results = ", ".join(f"{k} {v}" for k, v in sorted(p["plan_results"].items()))
            rows.append(
                (
                    "global plans",
                    f"{p['plan_requests']} requested ({results}), median planning "
                    f"{p['planning_time_median_s']:.3f} s, {p['worker_restarts']} worker restarts",
                )
            )
    rows += [
        ("result", str(path)),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    if result.reason == "interrupted":
        print(f"icf: interrupted at t = {result.duration:.2f} s; the run so far is in {path}",
              file=sys.stderr)  # fmt: skip
        return 130
    return 0 if result.success else 1
