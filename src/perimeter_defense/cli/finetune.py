"""``finetune``: a policy-gradient fine-tune of a coordination network on the team's captures."""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path

from perimeter_defense.cli.arguments import (
    add_list_option,
    check_output_suffix,
    finite_float,
    positive_int,
    seed_int,
)

#: The learning curve the command draws into the run folder.
CURVE_FILE = "curve.png"


def add_finetune(sub: argparse._SubParsersAction) -> None:
    from perimeter_defense.learn.finetune_config import FinetuneConfig

    d = FinetuneConfig(checkpoint="default")
    p = sub.add_parser(
        "finetune",
        help="fine-tune a coordination network (gnn) on its own games' captures (REINFORCE)",
        description="Plays the network's own games by a sample of its softmax (gnn-sampled's"
        " decoding), each scenario several times, and moves it toward the choices of the games"
        " that caught more than their scenario's mean, staying near the imitation network (a KL"
        " term). Writes config.json, model.pt, state.pt, log.json and curve.png into the run"
        " folder; rerunning the same command resumes after the last finished iteration.",
    )
    p.add_argument("--out", required=True, help="run folder (required)")
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="FILE.pt",
        help="the imitation network to start from and stay near (default: the shipped gnn)",
    )
    add_list_option(p, "--sizes", positive_int, d.sizes, "N", "team sizes (default: 10,20,40)")
    p.add_argument(
        "--scenarios",
        type=positive_int,
        default=d.scenarios,
        help=f"scenarios per team size and iteration (default: {d.scenarios})",
    )
    p.add_argument(
        "--rollouts",
        type=positive_int,
        default=d.rollouts,
        help="games of each scenario, each with its own noise; the advantage is taken among"
        f" them (default: {d.rollouts})",
    )
    p.add_argument(
        "--iterations",
        type=positive_int,
        default=d.iterations,
        help=f"updates (default: {d.iterations})",
    )
    p.add_argument("--lr", type=finite_float, default=d.lr, help=f"learning rate (default: {d.lr})")
    p.add_argument(
        "--temperature",
        type=finite_float,
        default=d.temperature,
        help=f"temperature of the sampled decisions (default: {d.temperature}, gnn-sampled's)",
    )
    p.add_argument(
        "--kl-weight",
        type=finite_float,
        default=d.kl_weight,
        help=f"weight of KL(pi || pi_imitation) (default: {d.kl_weight})",
    )
    p.add_argument(
        "--replan-every",
        type=positive_int,
        default=d.replan_every,
        help=f"steps between two decisions (default: {d.replan_every}, gnn's 10 Hz)",
    )
    p.add_argument("--seed", type=seed_int, default=d.seed, help=f"seed (default: {d.seed})")
    p.add_argument(
        "--fresh",
        action="store_true",
        help="start from fresh weights of the checkpoint's architecture: RL from scratch"
        " (pair it with --kl-weight 0; default: the checkpoint's weights)",
    )


def run_finetune(args: argparse.Namespace) -> int:
    from perimeter_defense.learn.finetune_config import FinetuneConfig
    from perimeter_defense.learn.paths import default_checkpoint

    checkpoint = args.checkpoint or str(default_checkpoint("gnn"))
    check_output_suffix(checkpoint, ".pt", "--checkpoint")
    values = {
        f.name: getattr(args, f.name) for f in fields(FinetuneConfig) if f.name != "checkpoint"
    }
    config = FinetuneConfig(checkpoint=checkpoint, **values)  # checked before PyTorch loads
    from perimeter_defense.learn.finetune import MODEL_FILE, finetune

    history = finetune(config, args.out, log=lambda line: print(line, flush=True))
    from perimeter_defense.experiments.learning_curves import finetune_curve

    finetune_curve(history, Path(args.out) / CURVE_FILE)
    print(f"{len(history)} iterations; network in {args.out}/{MODEL_FILE}, curve {CURVE_FILE}")
    return 0
