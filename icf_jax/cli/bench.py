"""``icf bench table|random|mbm|ablation``: the benchmark suites (``icf_jax.bench``; resumable,
reports in ``--out``)."""

from __future__ import annotations

import argparse

from .common import add_profile_option, integer, low_latency, seconds, writable


def add(sub) -> None:
    from ..bench.table import SCENARIOS as TABLE_SCENARIOS
    from ..planners.profile import ABLATION_VARIANTS

    bench = sub.add_parser("bench", help="benchmark suites: table, random, mbm, ablation")
    suites = bench.add_subparsers(dest="suite", required=True)
    table = suites.add_parser("table", help="the paper's comparison table on the five scenarios")
    table.add_argument(
        "--scenarios",
        nargs="+",
        help="some of the five scenarios, or scene files (docs/scenarios.md)",
    )
    table.add_argument(
        "--successes", type=integer(1), default=10, help="stochastic methods: successes wanted"
    )
    table.add_argument(
        "--max-attempts",
        type=integer(1),
        default=15,
        help="stochastic methods: cap on runs per cell",
    )
    table.add_argument(
        "--robot",
        help="an embedded robot to pose the scenarios for: panda or ur5e (default: the Panda)",
    )
    add_profile_option(table)
    rnd = suites.add_parser("random", help="randomized scenarios from the generator")
    rnd.add_argument(
        "--robot",
        help="an embedded robot to generate the problems for: panda or ur5e (default: the Panda)",
    )
    rnd.add_argument("--n", type=integer(1), default=200, help="number of scenarios")
    rnd.add_argument("--seed", type=integer(0), default=0, help="first generator seed")
    rnd.add_argument("--time-limit", type=seconds(3600), default=60.0, help="per run [s]")
    rnd.add_argument(
        "--refine",
        type=integer(0, 1000),
        default=0,
        metavar="N",
        help="agent planners refine (optax steps)",
    )
    mbm = suites.add_parser("mbm", help="MotionBenchMaker problems (folder of families)")
    mbm.add_argument("path", help="folder of problem families, e.g. ../shared/data/mbm/problems")
    pick = mbm.add_mutually_exclusive_group()
    pick.add_argument("--first", type=integer(1), default=10, help="first N problems per family")
    pick.add_argument("--sample", type=integer(1), help="N problems per family drawn with --seed")
    mbm.add_argument("--seed", type=integer(0), default=0, help="seed of --sample")
    mbm.add_argument(
        "--urdf",
        help="robot URDF (default: panda_mbm/panda_spherized.urdf beside PATH or above it); "
        "MotionBenchMaker's problems are the Panda's (their starts and goals are its joint "
        "configurations), so this suite has no --robot",
    )
    abl = suites.add_parser(
        "ablation",
        help="ICF with each of this library's departures from the paper switched off, and the "
        "paper profile (docs/results.md)",
    )
    abl.add_argument("--seeds", type=integer(1), default=10, help="runs per scenario")
    abl.add_argument(
        "--n", type=integer(0), default=200, help="randomized scenarios (0: scenarios only)"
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
        "--robot",
        help="an embedded robot to pose the scenarios and generate the problems for: panda or "
        "ur5e (default: the Panda)",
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
            type=integer(1, 100_000),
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
            type=seconds(3600),
            default=0.5,
            help="planning time of global planners [s]",
        )
    bench.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from ..bench.backends import Backend

    if args.backend == "local":
        low_latency()
    jobs = args.jobs if args.jobs is not None or args.backend == "ray" else 1
    backend = Backend(args.backend, jobs, args.address)
    args.out = str(writable(args.out or f"out/bench-{args.suite}", "--out"))
    if args.suite == "table":
        from ..bench.runs import profile_label
        from ..bench.table import GLOBAL, REACTIVE, SCENARIOS, bench_table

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
        from ..bench.table import markdown as table_markdown

        print(table_markdown(report["rows"]))
    elif args.suite == "ablation":
        from ..bench.ablation import bench_ablation
        from ..bench.ablation import markdown as ablation_markdown

        report = bench_ablation(
            args.out,
            seeds=args.seeds,
            n=args.n,
            method=args.method,
            names=args.variants,
            scenarios=args.scenarios,
            budget=args.budget,
            backend=backend,
            robot=args.robot,
        )
        print(ablation_markdown(report["rows"]))
    elif args.suite == "random":
        from ..bench.suite import RANDOM_METHODS, bench_random, markdown

        report = bench_random(
            args.n,
            args.seed,
            methods=args.methods or RANDOM_METHODS,
            out=args.out,
            time_limit=args.time_limit,
            budget=args.budget,
            backend=backend,
            refine=args.refine,
            robot=args.robot,
        )
        print(markdown(report["rows"]))
    else:
        from ..bench.suite import MBM_METHODS, bench_mbm, markdown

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
