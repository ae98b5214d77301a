"""The ``icf`` command.

``icf run SCENARIO --method M`` simulates a planner on a scenario (progress bar, metrics table,
``result.json`` with a top-level ``success`` and ``trajectory.npz`` in ``--out``); exit code 0 if
the goal was reached, 1 if the run ended otherwise (collision, stall, timeout), 2 for bad input.
``icf bench table|random|mbm`` runs the benchmark suites (``icf_jax.bench``; resumable, reports in
``--out``). ``icf demo`` prints the embedded Panda's kinematics and times jitted FK + Jacobians.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _demo(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp

    from .robot.kinematics import forward_kinematics, jacobians
    from .robot.model import RobotModel
    from .robot.source import PANDA_HOME, load_mjmodel, panda_mjmodel

    mj = load_mjmodel(args.model) if args.model else panda_mjmodel()
    model = RobotModel.from_mjmodel(mj, dtype=jnp.float32)
    q = PANDA_HOME if model.num_joints == 7 and not args.model else np.zeros(model.num_joints)
    q = np.clip(q, model.q_lower, model.q_upper).astype(np.float32)

    print(
        f"robot '{model.name}': {model.num_joints} joints, {model.num_bodies} bodies, "
        f"{model.num_spheres} collision spheres, control points {list(model.cp_names)}"
    )
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()})")

    def fk_jac(q):
        kin = forward_kinematics(model, q)
        return kin, jacobians(model, kin)

    single = jax.jit(fk_jac)
    t0 = time.perf_counter()
    kin, jac = jax.block_until_ready(single(q))
    compile_s = time.perf_counter() - t0
    np.set_printoptions(precision=4, suppress=True)
    print(f"q = {q}")
    print(f"end effector position [m]: {np.asarray(kin.ee_pos)}")
    print(f"end effector rotation:\n{np.asarray(kin.ee_rot)}")
    print(f"control points [m]:\n{np.asarray(kin.cp_pos)}")
    print(f"end-effector Jacobian (linear over angular):\n{np.asarray(jac.ee)}")

    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        out = single(q)
    jax.block_until_ready(out)
    per_call_us = (time.perf_counter() - t0) / n * 1e6

    batch = args.batch
    qs = (
        np.random.default_rng(0)
        .uniform(
            np.asarray(model.q_lower), np.asarray(model.q_upper), size=(batch, model.num_joints)
        )
        .astype(np.float32)
    )
    batched = jax.jit(jax.vmap(fk_jac))
    t0 = time.perf_counter()
    jax.block_until_ready(batched(qs))
    batch_compile_s = time.perf_counter() - t0
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        out = batched(qs)
    jax.block_until_ready(out)
    batch_s = (time.perf_counter() - t0) / reps
    print(
        f"FK + Jacobians, one configuration: compile {compile_s:.2f} s, "
        f"run {per_call_us:.1f} us per call (incl. dispatch)"
    )
    print(
        f"FK + Jacobians, batch of {batch}: compile {batch_compile_s:.2f} s, run "
        f"{batch_s * 1e3:.2f} ms ({batch / batch_s:,.0f} configurations/s)"
    )
    return 0


def _low_latency() -> None:
    """The low-latency CPU settings (``icf_jax.runtime``) for this command; where ``main`` is
    called in a process that has computed with JAX already (a notebook, the tests), that
    process's settings stay."""
    from .runtime import configure_low_latency

    try:
        configure_low_latency()
    except RuntimeError:
        pass


def _integer(lo: int, hi: int | None = None):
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


def _seconds(hi: float):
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


def _writable(folder: str | os.PathLike[str], what: str) -> Path:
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


def _parse_overrides(items: Sequence[str]) -> dict[str, float]:
    from .control import check_param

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

    from .robot.ik import solve_ik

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
    _low_latency()

    from .planners.registry import GLOBAL_METHODS, METHODS, make_planner
    from .sim.open_loop import simulate_global
    from .sim.simulate import MODES, simulate
    from .world.scene import build_world
    from .world.scene_files import resolve_scenario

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
    out = _writable(args.out or Path("out") / f"{name}-{args.method}", "--out")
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
            from .world.camera import DepthSensor, cameras_from_names

            cameras = cameras_from_names(args.cameras)
            sensor = DepthSensor(scenario.obstacles, cameras, seed=args.seed,
                                 max_obstacles=world.obstacles.capacity)  # fmt: skip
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


def _viz(args: argparse.Namespace) -> int:
    from .planners.registry import METHODS
    from .world.scene_files import resolve_scenario

    _low_latency()
    # a bad name, file or robot: one message before the server starts
    resolve_scenario(args.scenario, robot=args.robot)
    if args.method not in METHODS:
        raise ValueError(f"unknown method {args.method!r}; expected one of {sorted(METHODS)}")
    if args.record:
        _writable(Path(args.record).parent, "--record")
    from .viz.app import Viewer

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
    return _serve(viewer.stop)


def _serve(stop) -> int:
    """Keep a viser server running until Ctrl-C, then ``stop`` it."""
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        stop()
    return 0


def _bench(args: argparse.Namespace) -> int:
    from .bench.backends import Backend

    if args.backend == "local":
        _low_latency()
    jobs = args.jobs if args.jobs is not None or args.backend == "ray" else 1
    backend = Backend(args.backend, jobs, args.address)
    args.out = str(_writable(args.out or f"out/bench-{args.suite}", "--out"))
    if args.suite == "table":
        from .bench.runs import profile_label
        from .bench.table import GLOBAL, REACTIVE, SCENARIOS, bench_table

        report = bench_table(
            args.out,
            methods=[profile_label(m, args.profile) for m in args.methods or REACTIVE + GLOBAL],
            scenarios=args.scenarios or SCENARIOS,
            successes=args.successes,
            max_attempts=args.max_attempts,
            budget=args.budget,
            backend=backend,
            robot=args.robot,
        )
        from .bench.table import markdown as table_markdown

        print(table_markdown(report["rows"]))
    elif args.suite == "ablation":
        from .bench.ablation import bench_ablation
        from .bench.ablation import markdown as ablation_markdown

        report = bench_ablation(
            args.out,
            seeds=args.seeds,
            n=args.n,
            method=args.method,
            names=args.variants,
            scenarios=args.scenarios,
            budget=args.budget,
            backend=backend,
        )
        print(ablation_markdown(report["rows"]))
    elif args.suite == "random":
        from .bench.suite import RANDOM_METHODS, bench_random, markdown

        report = bench_random(
            args.n,
            args.seed,
            methods=args.methods or RANDOM_METHODS,
            out=args.out,
            time_limit=args.time_limit,
            budget=args.budget,
            backend=backend,
            refine=args.refine,
        )
        print(markdown(report["rows"]))
    else:
        from .bench.suite import MBM_METHODS, bench_mbm, markdown

        report = bench_mbm(
            args.path,
            methods=args.methods or MBM_METHODS,
            first=args.first if args.sample is None else None,
            sample=args.sample,
            seed=args.seed,
            urdf=args.urdf,
            out=args.out,
            budget=args.budget,
            backend=backend,
        )
        print(markdown(report["rows"], "family/method"))
    print(f"device: {report['device']}; {report['wall_s_this_call'] / 60:.1f} min of wall time")
    return 0


def _replay(args: argparse.Namespace) -> int:
    if args.record:
        _writable(Path(args.record).parent, "--record")
    from .viz.replay import RunReplay, load_run

    run = load_run(args.folder)
    replay = RunReplay(run, host=args.host, port=args.port, urdf=args.urdf)
    print(
        f"icf replay: http://{args.host}:{replay.port} ({run['scenario']}, {run['method']}, "
        f"{run['t'][-1]:.1f} s)",
        flush=True,
    )
    if args.record:
        print(f"recording written: {replay.record(args.record)}", flush=True)
    return _serve(replay.stop)


def build_parser() -> argparse.ArgumentParser:
    from .bench.table import SCENARIOS as TABLE_SCENARIOS
    from .planners.profile import ABLATION_VARIANTS, PROFILES

    parser = argparse.ArgumentParser(prog="icf", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a planner on a scenario")
    scenario_help = (
        "static1, static2, dynamic1, dynamic2, complex, or a scene file: a MotionBenchMaker / "
        "MoveIt planning scene (sceneNNNN.yaml, its requestNNNN.yaml beside it) or an icf_jax "
        "scenario file (docs/scenarios.md)"
    )
    run.add_argument("scenario", help=scenario_help)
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
        type=_seconds(3600),
        default=5.0,
        help="planning time of a global planner alone [s]",
    )
    run.add_argument(
        "--mode",
        default="lockstep",
        help="lockstep (simulated time, deterministic; default) or realtime (wall clock)",
    )
    run.add_argument("--seed", type=_integer(0), default=0, help="seed of the random heuristics")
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
        type=_integer(0, 1000),
        default=0,
        metavar="N",
        help="agent planners: N optax steps on the best agent's field vectors each cycle",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    viz = sub.add_parser("viz", help="run a planner live in the browser (viser)")
    viz.add_argument("scenario", help=scenario_help)
    viz.add_argument("--method", default="cfp", help="any method of `icf run` (default: cfp)")
    viz.add_argument("--host", default="127.0.0.1")
    viz.add_argument("--port", type=_integer(1, 65535), default=8080)
    viz.add_argument("--paused", action="store_true", help="start paused")
    viz.add_argument("--record", help="first write a .viser recording of --seconds to this file")
    viz.add_argument("--seconds", type=_seconds(3600), default=5.0, help="length of --record [s]")
    viz.add_argument(
        "--urdf", help="show this URDF's visual meshes (same arm), e.g. .../panda_mbm/panda.urdf"
    )
    for p in (run, viz):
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
    viz.set_defaults(func=_viz)
    replay = sub.add_parser("replay", help="show a recorded run (an `icf run --out` folder)")
    replay.add_argument("folder", help="folder with result.json and trajectory.npz")
    replay.add_argument("--host", default="127.0.0.1")
    replay.add_argument("--port", type=_integer(1, 65535), default=8080)
    replay.add_argument("--urdf", help="show this URDF's visual meshes (same arm)")
    replay.add_argument("--record", help="write the whole run as a .viser recording first")
    replay.set_defaults(func=_replay)
    bench = sub.add_parser("bench", help="benchmark suites: table, random, mbm, ablation")
    suites = bench.add_subparsers(dest="suite", required=True)
    table = suites.add_parser("table", help="the paper's comparison table on the five scenarios")
    table.add_argument(
        "--scenarios",
        nargs="+",
        help="some of the five scenarios, or scene files (docs/scenarios.md)",
    )
    table.add_argument(
        "--successes", type=_integer(1), default=10, help="stochastic methods: successes wanted"
    )
    table.add_argument(
        "--max-attempts",
        type=_integer(1),
        default=15,
        help="stochastic methods: cap on runs per cell",
    )
    table.add_argument(
        "--robot",
        help="an embedded robot to pose the scenarios for: panda or ur5e (default: the Panda)",
    )
    for p in (run, table):
        p.add_argument(
            "--profile",
            choices=sorted(PROFILES),
            default="default",
            help="the system around the paper's equations: this library's (default) or the "
            "paper's as written (paper; docs/planners.md lists the differences)",
        )
    rnd = suites.add_parser("random", help="randomized scenarios from the generator")
    rnd.add_argument("--n", type=_integer(1), default=200, help="number of scenarios")
    rnd.add_argument("--seed", type=_integer(0), default=0, help="first generator seed")
    rnd.add_argument("--time-limit", type=_seconds(3600), default=60.0, help="per run [s]")
    rnd.add_argument(
        "--refine",
        type=_integer(0, 1000),
        default=0,
        metavar="N",
        help="agent planners refine (optax steps)",
    )
    mbm = suites.add_parser("mbm", help="MotionBenchMaker problems (folder of families)")
    mbm.add_argument("path", help="folder of problem families, e.g. ../shared/data/mbm/problems")
    pick = mbm.add_mutually_exclusive_group()
    pick.add_argument("--first", type=_integer(1), default=10, help="first N problems per family")
    pick.add_argument("--sample", type=_integer(1), help="N problems per family drawn with --seed")
    mbm.add_argument("--seed", type=_integer(0), default=0, help="seed of --sample")
    mbm.add_argument(
        "--urdf",
        help="robot URDF (default: panda_mbm/panda_spherized.urdf beside PATH or above it)",
    )
    abl = suites.add_parser(
        "ablation",
        help="ICF with each of this library's departures from the paper switched off, and the "
        "paper profile (docs/results.md)",
    )
    abl.add_argument("--seeds", type=_integer(1), default=10, help="runs per scenario")
    abl.add_argument(
        "--n", type=_integer(0), default=200, help="randomized scenarios (0: scenarios only)"
    )
    abl.add_argument(
        "--method",
        choices=("icf-prm", "icf-rrtstar", "icf-rrtconnect"),
        default="icf-prm",
        help="the ICF method varied",
    )
    abl.add_argument(
        "--variants",
        nargs="+",
        choices=ABLATION_VARIANTS,
        help="some of the variants (default: all)",
    )
    abl.add_argument(
        "--scenarios",
        nargs="+",
        choices=TABLE_SCENARIOS,
        default=list(TABLE_SCENARIOS),
        help="some of the five scenarios",
    )
    for p in (table, rnd, mbm):
        p.add_argument("--methods", nargs="+", help="methods to run (default: the suite's)")
    for p in (table, rnd, mbm, abl):
        p.add_argument("--out", help="output folder (default: out/bench-SUITE)")
        p.add_argument(
            "--jobs",
            type=_integer(1, 100_000),
            help="runs at a time: worker processes (local; default 1) or Ray tasks (ray; "
            "default: the cluster's CPUs)",
        )
        p.add_argument(
            "--backend",
            choices=("local", "ray"),
            default="local",
            help="where runs execute: local processes (default) or Ray tasks (the cluster "
            "extra; docs/cluster.md)",
        )
        p.add_argument(
            "--address",
            help="--backend ray: the cluster's address, e.g. auto or ray://HEAD:10001 (default: "
            "start a local Ray for this suite)",
        )
        p.add_argument(
            "--budget",
            type=_seconds(3600),
            default=0.5,
            help="planning time of global planners [s]",
        )
    bench.set_defaults(func=_bench)
    demo = sub.add_parser("demo", help="kinematics demo on the embedded Panda (or --model)")
    demo.add_argument(
        "--model", help="MJCF or URDF file with an 'ee' site (default: embedded Panda)"
    )
    demo.add_argument(
        "--batch", type=_integer(1, 1 << 20), default=1024, help="batch size for the vmap timing"
    )
    demo.set_defaults(func=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .robot.source import RobotModelError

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


if __name__ == "__main__":
    sys.exit(main())
