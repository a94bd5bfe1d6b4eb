"""``dagger``: the learned coordination network trained by DAgger (roll out, label, train)."""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import fields

from perimeter_defense.cli.arguments import (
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
from perimeter_defense.io import check_not_a_run_file, check_run_folder, run_folder_lock


def dagger_sizes(text: str) -> tuple[tuple[int, ...], ...]:
    """Argument type of ``--sizes``: ``"10:48,20:24"`` -> ``((10, 48), (20, 24))``."""
    from perimeter_defense.learn.dagger_config import parse_sizes

    try:
        return parse_sizes(text)
    except PerimeterDefenseError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_dagger(sub: argparse._SubParsersAction) -> None:
    from perimeter_defense.learn.coordination_inputs import EXPERT_SEES, LENGTHS
    from perimeter_defense.learn.dagger_config import (
        VALIDATION_SPLITS,
        DaggerConfig,
        format_sizes,
    )
    from perimeter_defense.sim.perception import CANDIDATE_ORDERS

    d = DaggerConfig()
    p = sub.add_parser(
        "dagger",
        help="train the learned coordination policy gnn (or mlp) by DAgger on its own games",
        description="Round 0 records expert games, each later round the previous network's own"
        " games; every state is labelled by the expert and the network is retrained on all"
        " rounds so far. Writes config.json, data-round<r>.npz, model-round<r>.pt, log.json and"
        " log.txt into the run folder; rerunning the same command resumes an interrupted run.",
    )
    p.add_argument(
        "--out", required=True, help="run folder: datasets, networks, log.json (required)"
    )
    p.add_argument(
        "--rounds",
        type=non_negative_int,
        default=d.rounds,
        help=f"DAgger rounds after the expert's round 0 (default: {d.rounds})",
    )
    p.add_argument(
        "--sizes",
        type=dagger_sizes,
        default=d.sizes,
        metavar="N:GAMES[:EVERY],...",
        help="team sizes and games played at each per round, optionally the steps between two"
        f" kept states at that size (default: {format_sizes(d.sizes)})",
    )
    p.add_argument(
        "--calibrated-sizes",
        type=dagger_sizes,
        default=d.calibrated_sizes,
        metavar="N:GAMES[:EVERY],...",
        help="team sizes also played under --preset calibrated's scenario (intruders on the"
        " annulus), so one network learns both presets' games (default: none)",
    )
    p.add_argument(
        "--record-every",
        type=positive_int,
        default=d.record_every,
        help=f"keep one state every this many steps of a game (default: {d.record_every})",
    )
    p.add_argument(
        "--max-states",
        type=positive_int,
        default=d.max_states,
        help="keep at most this many states per team size and round (default: all)",
    )
    p.add_argument(
        "--epochs",
        type=positive_int,
        default=d.epochs,
        help=f"epochs of round 0, and of every round without --warm-start (default: {d.epochs})",
    )
    p.add_argument(
        "--epochs-later",
        type=positive_int,
        default=d.epochs_later,
        help=f"epochs of each later round under --warm-start (default: {d.epochs_later})",
    )
    p.add_argument(
        "--epochs-last",
        type=positive_int,
        default=d.epochs_last,
        help="epochs of the last round (default: --epochs-later, or --epochs without warm start)",
    )
    p.add_argument(
        "--warm-start",
        action="store_true",
        help="start each round from the previous round's network (default: fresh weights)",
    )
    p.add_argument(
        "--lr",
        type=finite_float,
        default=d.lr,
        help=f"initial learning rate, cosine-annealed to 2%% of it (default: {d.lr})",
    )
    net = p.add_argument_group("network")
    net.add_argument(
        "--hidden", type=positive_int, default=d.hidden, help=f"hidden width (default: {d.hidden})"
    )
    net.add_argument(
        "--message",
        type=positive_int,
        default=d.message,
        help=f"message width (default: {d.message})",
    )
    net.add_argument(
        "--rounds-mp",
        type=non_negative_int,
        default=d.rounds_mp,
        help=f"message-passing rounds, each one hop (<= K; default: {d.rounds_mp})",
    )
    net.add_argument(
        "--sigma",
        type=finite_float,
        default=d.sigma,
        help="width of the kernel matching candidates by position, in the units of --lengths"
        f" (default: {d.sigma})",
    )
    net.add_argument(
        "--lengths",
        default=d.lengths,
        choices=LENGTHS,
        help="units of the input lengths: metres (the same local picture at every N) or radius"
        f" (over R) (default: {d.lengths})",
    )
    net.add_argument(
        "--no-breaching-feature",
        dest="breaching_feature",
        action="store_false",
        help="leave out each candidate's breaching-point channel (default: with it)",
    )
    net.add_argument(
        "--no-messages",
        dest="use_messages",
        action="store_false",
        help="no communication: the mlp policy's network (default: messages)",
    )
    net.add_argument(
        "--wide-view",
        action="store_true",
        help="give the network the wide view, a histogram of every intruder each defender"
        " senses around the perimeter, beside its candidates (default: candidates only)",
    )
    net.add_argument(
        "--defender-rounds",
        type=non_negative_int,
        default=d.defender_rounds,
        help="rounds of learned defender-to-defender messages on every edge, each one hop"
        f" (default: {d.defender_rounds})",
    )
    net.add_argument(
        "--label-temperature",
        type=finite_float,
        default=d.label_temperature,
        metavar="METRES",
        help="soft heading labels: softmax of minus each candidate's breaching-point distance"
        f" to the expert target's over this temperature (default: {d.label_temperature}, hard)",
    )
    net.add_argument(
        "--aim-weight",
        type=finite_float,
        default=d.aim_weight,
        help="weight of the regression of the arc to the expert target's breaching point"
        f" (default: {d.aim_weight}, none)",
    )
    net.add_argument(
        "--coverage-weight",
        type=finite_float,
        default=d.coverage_weight,
        help="weight of the team's coverage loss: minus the log of the chance that some"
        " defender, each sampling its softmax, takes each intruder the labels give a defender"
        f" (default: {d.coverage_weight}, none)",
    )
    net.add_argument(
        "--coverage-temperature",
        type=finite_float,
        default=d.coverage_temperature,
        metavar="T",
        help="temperature of the softmax the coverage loss samples (gnn-sampled plays at 0.25;"
        f" default: {d.coverage_temperature})",
    )
    net.add_argument(
        "--validation",
        default=d.validation,
        choices=VALIDATION_SPLITS,
        help=f"hold out random states or whole games for validation (default: {d.validation})",
    )
    net.add_argument(
        "--candidates",
        default=d.candidates,
        choices=CANDIDATE_ORDERS,
        help="how each defender picks its candidates among what it senses: its nearest"
        " (distance, the paper's), its nearest in azimuth (azimuth), or half its nearest and"
        f" the others nearest in azimuth (mixed) (default: {d.candidates})",
    )
    p.add_argument("--seed", type=seed_int, default=d.seed, help="seed (default: 0)")
    p.add_argument(
        "--expert-sees",
        default=d.expert_sees,
        choices=EXPERT_SEES,
        help="labelling expert: full matching (all), each defender matched among its"
        " candidates (candidates), the full matching with outside targets as the candidate"
        " heading the same way (heading), or heading with the matching restricted to"
        f" --label-window metres of arc (window) (default: {d.expert_sees})",
    )
    p.add_argument(
        "--label-window",
        type=finite_float,
        default=d.label_window,
        metavar="METRES",
        help="under --expert-sees window: the arc along the perimeter around each defender"
        f" within which the labelling expert may give it a target (default: {d.label_window})",
    )
    p.add_argument(
        "--rollout-hold",
        action="store_true",
        help="the network's own games may hold (default: off)",
    )
    p.add_argument(
        "--keep-bonus",
        type=finite_float,
        default=d.keep_bonus,
        help="seconds of payoff by which the labelling expert prefers each defender's current"
        f" target, so labels keep a pursuit (default: {d.keep_bonus})",
    )
    p.add_argument(
        "--rollout-replan-every",
        type=positive_int,
        default=d.rollout_replan_every,
        help="the network decides every this many steps in its own games (gnn plays at 10;"
        f" default: {d.rollout_replan_every})",
    )
    p.add_argument(
        "--rollout-temperature",
        type=finite_float,
        default=d.rollout_temperature,
        metavar="T",
        help="the network's own games act by a sample of its softmax at this temperature, each"
        " defender's noise fixed for the game (gnn-sampled plays at 0.25; default:"
        f" {d.rollout_temperature}, the argmax)",
    )
    p.add_argument(
        "--no-round0-previous",
        dest="round0_previous",
        action="store_false",
        help="round 0 (expert games) without the previous-target input (default: with it)",
    )
    p.add_argument(
        "--export",
        default=None,
        metavar="FILE.pt",
        help="also write the last round's network to this file, not one the run writes"
        " (default: none)",
    )
    add_overwrite_option(p, "another recipe's run in --out (its config.json, rounds and logs)")
    g = p.add_argument_group("game")
    add_preset_option(g)
    add_rule_options(
        g,
        "--scenario-family",
        "--n-intruder-features",
        "--speed-ratio",
        "--capture-radius",
        "--dt",
        "--t-max",
    )


def dagger_config(args: argparse.Namespace):
    """The recipe of a ``dagger`` command line (checked): every field of ``DaggerConfig`` is the
    option of the same name, the game's rules come from the shared game options."""
    from perimeter_defense.learn.dagger_config import DaggerConfig

    values = {f.name: getattr(args, f.name) for f in fields(DaggerConfig) if f.name != "rules"}
    return DaggerConfig(**values, rules=build_rules(args))


def run_dagger(args: argparse.Namespace) -> int:
    check_output_suffix(args.export, ".pt", "--export")
    config = dagger_config(args)  # checked before PyTorch is imported: refusals stay fast
    from perimeter_defense.learn.dagger import run_dagger as dagger

    _check_dagger_outputs(config, args.out, args.export, args.overwrite)
    command = shlex.join(["perimeter-defense", *getattr(args, "argv", sys.argv[1:])])
    result = dagger(
        config,
        args.out,
        export=args.export,
        log=lambda line: print(line, flush=True),
        command=command,
    )
    print(f"{len(result['rounds'])} rounds; networks in {args.out}")
    return 0


def _check_dagger_outputs(config, out: str, export: str | None, overwrite: bool) -> None:
    """Before the run starts: ``--export`` is no file the run writes, and ``--out`` holds no
    other run's results (``io.check_run_folder``; ``--overwrite`` removes them)."""
    from pathlib import Path

    from perimeter_defense.learn import dagger

    writes = [*dagger.run_files(config), dagger.LOG_TEXT]
    if export:
        check_not_a_run_file(export, out, [*writes, dagger.LOCK_FILE], "--export")
    folder = Path(out)
    if not folder.is_dir():
        return
    with run_folder_lock(folder, dagger.LOCK_FILE):  # a running dagger's files are never removed
        check_run_folder(
            folder,
            [*writes, "data-round*.npz", "model-round*.pt"],  # an older recipe's rounds too
            dagger.CONFIG_FILE,
            _dagger_recipe,
            config.to_json(),
            "DAgger run",
            overwrite,
        )


def _dagger_recipe(record: object) -> object:
    """The recipe a DAgger run's ``config.json`` records (None for another kind of record)."""
    from perimeter_defense.learn.dagger import RUN_FORMAT

    if not isinstance(record, dict) or record.get("format") != RUN_FORMAT:
        return None
    return record.get("dagger_config")
