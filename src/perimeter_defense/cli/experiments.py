"""``demo``, ``benchmark``, ``evaluate`` and ``reproduce``: the experiment commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from perimeter_defense.cli.arguments import (
    add_execution_options,
    add_game_options,
    add_list_option,
    add_negotiate_option,
    add_overwrite_option,
    add_preset_option,
    build_game_config,
    build_rules,
    build_scenario_config,
    check_output_suffix,
    check_sweep,
    finite_float,
    name_item,
    plural,
    positive_int,
    seed_int,
    with_negotiated,
    worker_count,
)
from perimeter_defense.errors import PerimeterDefenseError


def add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="play the demo games with every policy and draw them",
        description="Play a 10-vs-10 and a 20-vs-20 game with every registered "
        "policy on the same seed; print the captures per policy and "
        "write top-view pictures and summary.json.",
    )
    p.add_argument("--out", default="demo-out", help="output folder (default: demo-out)")
    p.add_argument(
        "--seed",
        type=seed_int,
        default=0,
        help="seed of every game, shared by all policies (default: 0)",
    )
    add_list_option(
        p,
        "--sizes",
        positive_int,
        None,
        "N",
        "team sizes, one N-vs-N game each (default: 10,20)",
    )
    add_list_option(
        p,
        "--policies",
        name_item,
        None,
        "NAME",
        "policies to play (default: every registered one)",
    )
    add_negotiate_option(p)
    add_game_options(p)


def run_demo(args: argparse.Namespace) -> int:
    from perimeter_defense.experiments.demo import DEMO_SIZES, run_demo
    from perimeter_defense.policies.registry import is_known, policy_names

    policies = args.policies
    if policies is not None:
        unknown = [name for name in policies if not is_known(name)]
        if unknown:
            raise PerimeterDefenseError(
                f"unknown policy {unknown[0]!r}; choose one of {', '.join(policy_names())}"
            )
    if args.negotiate:
        policies = with_negotiated(policies if policies is not None else policy_names())
    run_demo(
        args.out,
        sizes=args.sizes or DEMO_SIZES,
        policies=policies,
        seed=args.seed,
        config=build_game_config(args),
        scenario_config=build_scenario_config(args),
    )
    return 0


# ----------------------------------------------------------------------------------------
# benchmark


def add_benchmark(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "benchmark",
        help="measure speed against baselines run in the same process",
        description="Time the solver, the expert, the game loop, the learned policies, "
        "demonstration generation and evaluation, each against a baseline timed in the same "
        "process; print the figures and pass/fail against each section's targets.",
    )
    p.add_argument(
        "--quick", action="store_true", help="smaller sizes, a few seconds (default: off)"
    )
    p.add_argument(
        "--large",
        action="store_true",
        help="also play one whole 1000-vs-1000 game per policy and whole 10,000-vs-10,000"
        " games of gnn and random (hours; ignored with --quick; default: off)",
    )
    p.add_argument(
        "--json",
        default=None,
        metavar="FILE.json",
        help="also write the figures as JSON (default: none)",
    )


def run_benchmark(args: argparse.Namespace) -> int:
    from perimeter_defense.experiments import benchmark

    check_output_suffix(args.json, ".json", "--json")
    report = benchmark.run_benchmarks(quick=args.quick, large=args.large)
    print(benchmark.format_report(report))
    if args.json:
        benchmark.write_report(report, args.json)
    return 0


# ----------------------------------------------------------------------------------------
# evaluate


def add_evaluate(sub: argparse._SubParsersAction) -> None:
    from perimeter_defense.experiments.evaluation import PAPER_POLICIES, PAPER_SIZES

    p = sub.add_parser(
        "evaluate",
        help="sweep policies x team sizes x seeded trials; tidy results",
        description="Play every policy on the same seeded scenarios (trial t at size N uses "
        "seed + t) and write results.csv, results.json and config.json. An "
        "interrupted run resumes from results.jsonl without replaying finished "
        "games.",
    )
    add_list_option(
        p,
        "--policies",
        name_item,
        PAPER_POLICIES,
        "NAME",
        f"policies to play (default: {','.join(PAPER_POLICIES)})",
    )
    add_negotiate_option(p)
    add_list_option(
        p,
        "--sizes",
        positive_int,
        PAPER_SIZES,
        "N",
        f"team sizes, N vs N (default: {','.join(map(str, PAPER_SIZES))})",
    )
    p.add_argument(
        "--trials",
        type=positive_int,
        default=10,
        help="seeded games per policy and size (default: 10)",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="trial t uses seed + t (default: 0)")
    p.add_argument("--out", required=True, help="output folder (required)")
    p.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="POLICY=FILE",
        help="checkpoint of a learned policy (repeatable; default: the shipped ones)",
    )
    p.add_argument(
        "--radius",
        type=finite_float,
        default=None,
        help="dome radius for every size (default: sqrt(N / 10))",
    )
    p.add_argument(
        "--n-intruder-features",
        type=positive_int,
        default=10,
        help="N_A^f, intruders each defender perceives (default: 10)",
    )
    add_overwrite_option(
        p, "another sweep's config.json, results.csv, results.json and results.jsonl in --out"
    )
    add_execution_options(p, "both give the same rows")
    add_game_options(p)


def _checkpoint_options(items: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise PerimeterDefenseError(f"--checkpoint expects POLICY=FILE; got {item!r}")
        if name in out:  # the last would win in silence
            raise PerimeterDefenseError(
                f"--checkpoint names {name!r} twice ({out[name]!r} and {path!r}); give one file"
                " per policy"
            )
        out[name] = path
    return out


def _evaluation_config(args: argparse.Namespace):
    from perimeter_defense.experiments.evaluation import EvaluationConfig

    # validates the rules before any work starts; no --replan-every means per-policy defaults
    return EvaluationConfig(
        policies=with_negotiated(args.policies) if args.negotiate else args.policies,
        sizes=args.sizes,
        trials=args.trials,
        seed=args.seed,
        replan_every=args.replan_every,
        radius=args.radius,
        checkpoints=_checkpoint_options(args.checkpoint),
        rules=build_rules(args, replan_every=args.replan_every or 1),
    )


def run_evaluate(args: argparse.Namespace) -> int:
    from perimeter_defense.experiments.evaluation import evaluate
    from perimeter_defense.experiments.tables import tables_markdown

    config = _evaluation_config(args)
    check_sweep(args, config)
    result = evaluate(
        config,
        args.out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress and sys.stderr.isatty(),
        overwrite=args.overwrite,
    )
    print(tables_markdown(result.rows))
    print(
        f"{plural(len(result.rows), 'game')} ({result.computed} played now, "
        f"{len(result.rows) - result.computed} from the log) in {result.wall_clock:.1f} s; "
        f"results in {args.out}"
    )
    return 0


# ----------------------------------------------------------------------------------------
# reproduce


def add_reproduce(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the paper's experiments and write REPORT.md with every figure",
        description="Run the sweeps of the paper, write REPORT.md with our tables beside the "
        "paper's, every figure as PNG, and a checklist of the paper's claims.",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--quick",
        action="store_true",
        help="use the shipped models (the default; under 10 minutes)",
    )
    mode.add_argument(
        "--full",
        action="store_true",
        help="regenerate demonstrations and retrain, as the paper did (default: --quick)",
    )
    p.add_argument("--out", required=True, help="output folder (required)")
    p.add_argument(
        "--trials",
        type=positive_int,
        default=None,
        help="seeded games per policy and size (default: 10)",
    )
    add_list_option(
        p,
        "--sizes",
        positive_int,
        None,
        "N",
        "team sizes; every sweep stays within them (default: the paper's)",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="trial t uses seed + t (default: 0)")
    p.add_argument(
        "--workers", type=worker_count, default=None, help="processes (default: every core)"
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="hide the progress bars (shown only on a terminal)",
    )
    add_preset_option(p)
    add_overwrite_option(
        p, "another configuration's report in --out, with its sweeps, datasets and networks"
    )
    p.add_argument(
        "--quadrotor",
        action="store_true",
        help="also run the quadrotor study into OUT/quadrotor (needs the robot extra; a small"
        " one with --quick, about 20 minutes with --full; default: off)",
    )


def run_reproduce(args: argparse.Namespace) -> int:
    from perimeter_defense.experiments.report import reproduce, sized_config

    config = sized_config(
        "full" if args.full else "quick",
        sizes=args.sizes,
        trials=args.trials,
        seed=args.seed,
        preset=args.preset or "default",
    )
    path = reproduce(
        config,
        args.out,
        workers=args.workers,
        progress=not args.no_progress and sys.stderr.isatty(),
        overwrite=args.overwrite,
    )
    print(f"report written to {path}")
    if args.quadrotor:
        from perimeter_defense.experiments.robot_study import (
            RobotStudyConfig,
            quick_config,
            robot_study,
        )

        study = RobotStudyConfig() if args.full else quick_config()
        robot_study(study, Path(args.out) / "quadrotor", log=lambda line: print(line, flush=True))
        print(f"quadrotor study written to {Path(args.out) / 'quadrotor'}")
    return 0
