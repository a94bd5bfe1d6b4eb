"""Command-line interface: parses arguments and calls library functions, nothing more.

Every subcommand is a pair ``_add_<name>(subparsers)`` / ``_run_<name>(args)`` listed in
:data:`COMMANDS`. A :class:`PerimeterDefenseError` (bad input) becomes a one-line message on
stderr and exit code 2; no traceback is shown for a user mistake.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from .errors import PerimeterDefenseError

# ----------------------------------------------------------------------------------------
# shared option groups


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _add_game_options(parser: argparse.ArgumentParser) -> None:
    """Rules of the game and the scenario family, shared by simulate, evaluate, generate."""
    g = parser.add_argument_group("game")
    g.add_argument("--intruder-strategy", default="matched",
                   help="intruders' strategy: matched, threat or radial (default: matched)")
    g.add_argument("--scenario-family", default="paper",
                   help="initial configurations: paper or annulus (default: paper)")
    g.add_argument("--dt", type=_finite_float, default=0.01, help="time step in s (default: 0.01)")
    g.add_argument("--capture-radius", type=_finite_float, default=0.02,
                   help="capture radius eps in m (default: 0.02)")
    g.add_argument("--speed-ratio", type=_finite_float, default=1.0,
                   help="nu = v_A / v_D (default: 1)")
    g.add_argument("--t-max", type=_finite_float, default=None,
                   help="horizon in s (default: 20 R / v_A)")
    g.add_argument("--replan-every", type=_positive_int, default=1,
                   help="re-run the policy every this many steps and at every event (default: 1)")


def _game_config(args: argparse.Namespace):
    from .game import GameConfig

    return GameConfig(
        defender_speed=1.0, intruder_speed=args.speed_ratio, capture_radius=args.capture_radius,
        dt=args.dt, t_max=args.t_max, intruder_strategy=args.intruder_strategy,
        replan_every=args.replan_every,
    )


def _scenario_config(args: argparse.Namespace):
    from .scenarios import ScenarioConfig

    return ScenarioConfig(name=args.scenario_family)


def _check_output_suffix(path: str | None, suffix: str, option: str) -> None:
    if path is not None and Path(path).suffix.lower() != suffix:
        raise PerimeterDefenseError(f"{option} expects a {suffix} file; got {path!r}")


# ----------------------------------------------------------------------------------------
# simulate


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="play games with one policy and summarise them",
                       description="Play N-vs-M games with one policy; print a summary.")
    p.add_argument("--policy", default="expert", help="defender policy (default: expert)")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint for a learned policy (default: the shipped one)")
    size = p.add_argument_group("team size")
    size.add_argument("--team-size", type=_non_negative_int, default=None,
                      help="N defenders against N intruders (default: 10)")
    size.add_argument("--defenders", type=_non_negative_int, default=None, help="N defenders")
    size.add_argument("--intruders", type=_non_negative_int, default=None, help="M intruders")
    p.add_argument("--seed", type=_non_negative_int, default=0,
                   help="seed of game 0; game k uses seed + k (default: 0)")
    p.add_argument("--games", type=_positive_int, default=1, help="games played at once (default: 1)")
    p.add_argument("--scenario", default=None, help="JSON scenario file instead of a sampled one")
    p.add_argument("--save-scenario", default=None, help="write the (first) scenario as JSON")
    _add_game_options(p)
    out = p.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print one JSON object")
    out.add_argument("--render", default=None, metavar="FILE.png",
                     help="draw the final top view of game 0")
    out.add_argument("--render-3d", default=None, metavar="FILE.png",
                     help="draw the final 3-D view of game 0")
    out.add_argument("--animate", default=None, metavar="FILE.gif", help="animate game 0")
    out.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _team_sizes(args: argparse.Namespace) -> tuple[int, int]:
    if args.team_size is not None and (args.defenders is not None or args.intruders is not None):
        raise PerimeterDefenseError("give either --team-size or --defenders/--intruders, not both")
    if args.team_size is not None:
        return args.team_size, args.team_size
    n = args.defenders if args.defenders is not None else 10
    m = args.intruders if args.intruders is not None else n
    return n, m


def _run_simulate(args: argparse.Namespace) -> int:
    from .game import play
    from .policies import make_policy
    from .scenarios import load_scenario, sample_scenario, save_scenario

    _check_output_suffix(args.render, ".png", "--render")
    _check_output_suffix(args.render_3d, ".png", "--render-3d")
    _check_output_suffix(args.animate, ".gif", "--animate")
    config = _game_config(args)
    scenario_config = _scenario_config(args)
    options = {"checkpoint": args.checkpoint} if args.checkpoint else {}
    policy = make_policy(args.policy, **options)
    if args.scenario is not None:
        if args.team_size is not None or args.defenders is not None or args.intruders is not None:
            raise PerimeterDefenseError("--scenario fixes the team sizes; drop --team-size/--defenders")
        scenario = load_scenario(args.scenario)
        if args.games != 1:
            raise PerimeterDefenseError("--scenario plays one game; drop --games")
    else:
        n, m = _team_sizes(args)
        scenario = sample_scenario(n, m, seed=args.seed, games=args.games, config=scenario_config)
    if args.save_scenario:
        save_scenario(scenario, args.save_scenario)
    wants_pictures = bool(args.render or args.render_3d or args.animate)
    result = play(scenario, policy, config, seed=args.seed, record=wants_pictures,
                  record_every=max(1, int(round(0.05 / config.dt))),
                  progress=not args.no_progress and not args.json and sys.stderr.isatty())
    summary = result.summary()
    summary.update(policy=args.policy, defenders=scenario.n_defenders,
                   intruders=scenario.n_intruders, radius=scenario.radius, seed=args.seed)
    if wants_pictures:
        from . import plotting

        if args.render:
            plotting.save_figure(plotting.plot_top_view(result.history[-1], result.radius,
                                                        title=_title(summary)), args.render)
        if args.render_3d:
            plotting.save_figure(plotting.plot_3d_view(result.history[-1], result.radius,
                                                       title=_title(summary)), args.render_3d)
        if args.animate:
            plotting.save_animation(result.history, result.radius, args.animate,
                                    title=_title(summary))
    if args.json:
        print(json.dumps(summary))
    else:
        print(_format_summary(summary))
    return 0


def _title(summary: dict) -> str:
    return (f"{summary['policy']}: {summary['defenders']} vs {summary['intruders']}, "
            f"{summary['captures']} captures, {summary['intrusions']} intrusions")


def _format_summary(s: dict) -> str:
    games = len(s["games"])
    total = s["intruders"] * games
    frac = s["captures"] / total if total else 0.0
    lines = [
        f"policy {s['policy']}: {s['defenders']} defenders vs {s['intruders']} intruders, "
        f"R = {s['radius']:.3f}, {games} game(s) from seed {s['seed']}",
        f"  captures   {s['captures']:6d}  ({frac:.1%} of intruders)",
        f"  intrusions {s['intrusions']:6d}",
        f"  unresolved {s['unresolved']:6d}",
        f"  steps {s['steps']}, simulated time {s['time']:.2f} s",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------
# benchmark


def _add_benchmark(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark", help="measure speed against baselines run in the same process")
    p.add_argument("--quick", action="store_true", help="smaller sizes, a few seconds")
    p.add_argument("--json", default=None, metavar="FILE.json", help="also write the figures as JSON")


def _run_benchmark(args: argparse.Namespace) -> int:
    from . import benchmark

    _check_output_suffix(args.json, ".json", "--json")
    report = benchmark.run_benchmarks(quick=args.quick)
    print(benchmark.format_report(report))
    if args.json:
        benchmark.write_report(report, args.json)
    return 0


# ----------------------------------------------------------------------------------------

Command = tuple[Callable[[argparse._SubParsersAction], None], Callable[[argparse.Namespace], int]]

#: Subcommands in the order ``--help`` lists them.
COMMANDS: dict[str, Command] = {
    "simulate": (_add_simulate, _run_simulate),
    "benchmark": (_add_benchmark, _run_benchmark),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="perimeter-defense",
                     description="Decentralized multi-agent perimeter defense on a hemisphere.")
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for add, _ in COMMANDS.values():
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command][1](args)
    except PerimeterDefenseError as exc:
        print(f"perimeter-defense {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"perimeter-defense {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
