"""``generate`` and ``train``: demonstrations from the expert, and the paper's networks
trained on them (``dagger``, the coordination network's training, is in
:mod:`perimeter_defense.cli.dagger`)."""

from __future__ import annotations

import argparse
import sys

from perimeter_defense.cli.arguments import (
    add_execution_options,
    add_overwrite_option,
    add_preset_option,
    add_rule_options,
    build_rules,
    check_output_suffix,
    finite_float,
    non_negative_int,
    positive_int,
    seed_int,
)
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import check_not_a_run_file

#: Most game states one ``generate`` part may record: about 24 GB of shards at N = 10 (2.4 kB a
#: state), and ``train`` holds a whole dataset in memory.
MAX_SAMPLES = 10_000_000


def sample_count(text: str) -> int:
    """Argument type of ``generate --samples``: a positive integer up to :data:`MAX_SAMPLES`."""
    value = positive_int(text)
    if value > MAX_SAMPLES:
        raise argparse.ArgumentTypeError(
            f"at most {MAX_SAMPLES:,} game states per part (about 2.4 kB each on disk at N = 10,"
            f" and train holds the whole dataset in memory); got {value:,}"
        )
    return value


def add_generate(sub: argparse._SubParsersAction) -> None:

    p = sub.add_parser(
        "generate",
        help="record expert demonstrations for imitation learning",
        description="Sample game states, label every defender with the expert's choice as a "
        "candidate slot, split 60/20/20 and write sharded .npz files with a "
        "manifest. Rerunning the same command resumes an interrupted run.",
    )
    p.add_argument(
        "--samples",
        type=sample_count,
        required=True,
        help=f"game states to record, at most {MAX_SAMPLES:,} (required)",
    )
    p.add_argument(
        "--team-size",
        type=positive_int,
        default=10,
        help="N defenders vs N intruders (default: 10)",
    )
    p.add_argument("--out", required=True, help="dataset folder (required)")
    p.add_argument("--seed", type=seed_int, default=0, help="dataset seed (default: 0)")
    p.add_argument(
        "--shard-size",
        type=positive_int,
        default=2000,
        help="states per shard file (default: 2000)",
    )
    add_rule_options(p, "--scenario-family")
    add_preset_option(p)
    add_rule_options(p, "--n-intruder-features", "--speed-ratio")
    p.add_argument(
        "--expert-sees",
        choices=("all", "candidates"),
        default="all",
        help="pairs the labelling expert may match: all (full information) or each "
        "defender's candidates (default: all)",
    )
    d = p.add_argument_group("aggregation (DAgger-style)")
    d.add_argument(
        "--dagger-policy",
        default=None,
        help="record the states visited by this policy's games instead of initial "
        "states, each labelled by the expert (default: none, initial states)",
    )
    d.add_argument(
        "--dagger-checkpoint",
        default=None,
        help="checkpoint of a learned --dagger-policy (default: the shipped one)",
    )
    d.add_argument(
        "--dagger-round",
        type=positive_int,
        default=1,
        help="aggregation round; each round is a new part of the dataset (default: 1)",
    )
    d.add_argument(
        "--record-every",
        type=positive_int,
        default=20,
        help="keep one state every this many steps of a rollout (default: 20)",
    )
    add_overwrite_option(p, "the part of --out made with other settings (its shards)")
    add_execution_options(p, "both write the same shards")


def run_generate(args: argparse.Namespace) -> int:
    import os

    from perimeter_defense.learn.datagen import DatagenConfig, generate, summary_lines

    if args.dagger_policy is None and (
        args.dagger_checkpoint is not None or args.dagger_round != 1
    ):
        raise PerimeterDefenseError("--dagger-checkpoint and --dagger-round need --dagger-policy")
    config = DatagenConfig(
        samples=args.samples,
        team_size=args.team_size,
        seed=args.seed,
        shard_size=args.shard_size,
        rules=build_rules(args),
        rollout_policy=args.dagger_policy,
        rollout_checkpoint=args.dagger_checkpoint,
        round=args.dagger_round if args.dagger_policy else 0,
        record_every=args.record_every,
        expert_sees=args.expert_sees,
    )
    part = generate(
        config,
        args.out,
        workers=args.workers or os.cpu_count() or 1,
        progress=not args.no_progress and sys.stderr.isatty(),
        backend=args.backend,
        address=args.address,
        overwrite=args.overwrite,
    )
    print("\n".join(summary_lines(part)))
    print(f"dataset in {args.out}")
    return 0


# ----------------------------------------------------------------------------------------
# train


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train the paper's networks (gnn-paper, mlp-paper) by imitating the expert",
        description="Cross-entropy against the expert's candidate slot; Adam (0.5, 0.999), "
        "learning rate cosine-annealed 5e-3 -> 1e-6. Writes best.pt, last.pt, "
        "metrics.csv and config.json into the run folder.",
    )
    p.add_argument("--data", required=True, help="dataset folder written by generate (required)")
    p.add_argument(
        "--model",
        type=paper_model,
        default="gnn-paper",
        help="the paper's network: gnn-paper (graph filters) or mlp-paper (none); the"
        " coordination policies gnn and mlp are trained by perimeter-defense dagger"
        " (default: gnn-paper)",
    )
    p.add_argument("--out", required=True, help="run folder (required)")
    p.add_argument("--epochs", type=positive_int, default=20, help="epochs (default: 20)")
    p.add_argument(
        "--batch-size", type=positive_int, default=64, help="game states per step (default: 64)"
    )
    p.add_argument(
        "--hops",
        type=non_negative_int,
        default=3,
        help="K, hops of the graph filters (default: 3)",
    )
    p.add_argument(
        "--lr", type=finite_float, default=5e-3, help="initial learning rate (default: 5e-3)"
    )
    p.add_argument(
        "--positions-only",
        action="store_true",
        help="leave out the candidates' payoffs from the inputs (default: off)",
    )
    p.add_argument(
        "--max-train-samples",
        type=positive_int,
        default=None,
        help="use at most this many training states (default: all)",
    )
    p.add_argument("--seed", type=seed_int, default=0, help="seed (default: 0)")
    p.add_argument(
        "--resume", action="store_true", help="continue from the run's last.pt (default: off)"
    )
    add_overwrite_option(
        p, "another run's config.json, best.pt, last.pt and metrics.csv in --out (no --resume)"
    )
    p.add_argument(
        "--export",
        default=None,
        metavar="FILE.pt",
        help="also write the best weights alone, a small file to ship (default: none)",
    )
    p.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="train on a dataset with parts that generate has not finished (default: refused)",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="hide the progress bars (shown only on a terminal)",
    )


def paper_model(text: str) -> str:
    """Argument type of ``train --model``: gnn-paper or mlp-paper, with a hint for the names of
    the coordination policies."""
    from perimeter_defense.learn.training import check_model

    try:
        return check_model(text)
    except PerimeterDefenseError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run_train(args: argparse.Namespace) -> int:
    from perimeter_defense.learn.checkpoint import export_checkpoint
    from perimeter_defense.learn.training import RUN_FILES, TrainConfig, train

    check_output_suffix(args.export, ".pt", "--export")
    if args.export:
        check_not_a_run_file(args.export, args.out, RUN_FILES, "--export")
    config = TrainConfig(
        model=args.model,
        hops=args.hops,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        payoff_feature=not args.positions_only,
        max_train_samples=args.max_train_samples,
        seed=args.seed,
    )
    result = train(
        args.data,
        args.out,
        config,
        resume=args.resume,
        progress=not args.no_progress and sys.stderr.isatty(),
        allow_incomplete=args.allow_incomplete,
        overwrite=args.overwrite,
    )
    for row in result["metrics"]:
        print(
            f"epoch {row['epoch']:3d}  loss {row['train_loss']:.4f}  "
            f"val accuracy {row['val_accuracy']:.4f}  ({row['seconds']:.1f} s)"
        )
    print(f"best validation accuracy {result['best_val_accuracy']:.4f}; checkpoints in {args.out}")
    if args.export:
        export_checkpoint(result["best"], args.export)
        print(f"weights written to {args.export}")
    return 0


# ----------------------------------------------------------------------------------------
# dagger
