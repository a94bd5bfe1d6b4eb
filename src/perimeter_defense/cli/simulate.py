"""``simulate``: play seeded games with one policy; print, render, animate, view or export them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from perimeter_defense.cli.arguments import (
    add_game_options,
    announce,
    build_rules,
    check_output_file,
    check_output_suffix,
    non_negative_int,
    plural,
    positive_int,
    seed_int,
)
from perimeter_defense.errors import PerimeterDefenseError


def frame_size(text: str) -> tuple[int, int]:
    """``"840x600"`` -> ``(840, 600)``."""
    width, sep, height = text.lower().partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        size = (0, 0)
    if not sep or min(size) < 1:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT in pixels, e.g. 840x600; got {text!r}"
        )
    return size


def add_simulate(sub: argparse._SubParsersAction) -> None:
    from perimeter_defense.policies.registry import policy_names

    p = sub.add_parser(
        "simulate",
        help="play games with one policy and summarise them",
        description="Play N-vs-M games with one policy; print a summary (a row per game when "
        "there are several); optionally draw, animate, view or export game 0.",
    )
    p.add_argument(
        "--policy",
        default="expert",
        metavar="NAME",
        help=f"defender policy: {', '.join(policy_names())} (default: expert)",
    )
    p.add_argument(
        "--negotiate",
        action="store_true",
        help="settle targets with the neighbours by the hand-written protocol before pursuing"
        " (decentralised policies; same as NAME+negotiate; default: off)",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        help="checkpoint of a learned policy (gnn, mlp; default: the shipped one)",
    )
    size = p.add_argument_group("team size")
    size.add_argument(
        "--team-size",
        type=positive_int,
        default=None,
        help="N defenders against N intruders (default: 10)",
    )
    size.add_argument(
        "--defenders", type=positive_int, default=None, help="N defenders (default: 10)"
    )
    size.add_argument(
        "--intruders",
        type=non_negative_int,
        default=None,
        help="M intruders (default: as many as defenders)",
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        default=0,
        help="seed of game 0; game k uses seed + k (default: 0)",
    )
    p.add_argument(
        "--games", type=positive_int, default=1, help="games played at once (default: 1)"
    )
    p.add_argument(
        "--scenario",
        default=None,
        metavar="FILE.json",
        help="play one game from a scenario file instead of a sampled one (default: none)",
    )
    p.add_argument(
        "--save-scenario",
        default=None,
        metavar="FILE.json",
        help="write the (first) scenario as JSON (default: none)",
    )
    p.add_argument(
        "--replay",
        default=None,
        metavar="FILE.npz",
        help="draw a trajectory written by --trajectory instead of playing (default: none)",
    )
    add_game_options(p)
    out = p.add_argument_group("output")
    out.add_argument(
        "--json", action="store_true", help="print one JSON object (default: a text summary)"
    )
    out.add_argument(
        "--render",
        default=None,
        metavar="FILE.png",
        help="draw the final top view of game 0 (default: none)",
    )
    out.add_argument(
        "--render-3d",
        default=None,
        metavar="FILE.png",
        help="draw the final 3-D view of game 0 (default: none)",
    )
    out.add_argument(
        "--animate",
        default=None,
        metavar="FILE.gif|FILE.mp4",
        help="animate game 0; MP4 needs the video extra (default: none)",
    )
    out.add_argument(
        "--fps", type=positive_int, default=10, help="frames per second of --animate (default: 10)"
    )
    out.add_argument(
        "--size",
        type=frame_size,
        default=(840, 600),
        metavar="WxH",
        help="frame size of --animate in pixels (default: 840x600)",
    )
    out.add_argument(
        "--view",
        default=None,
        metavar="FILE.html",
        help="interactive 3-D page of game 0 with play/pause and a time slider; needs the "
        "view extra (default: none)",
    )
    out.add_argument(
        "--trajectory",
        default=None,
        metavar="FILE.npz|FILE.csv",
        help="write every step of game 0 (see --trajectory-games) (default: none)",
    )
    out.add_argument(
        "--trajectory-games",
        choices=("first", "all"),
        default="first",
        help="games written by --trajectory: first (game 0) or all (default: first)",
    )
    out.add_argument(
        "--no-progress",
        action="store_true",
        help="hide the progress bars (shown only on a terminal)",
    )


def _team_sizes(args: argparse.Namespace) -> tuple[int, int]:
    if args.team_size is not None and (args.defenders is not None or args.intruders is not None):
        raise PerimeterDefenseError("give either --team-size or --defenders/--intruders, not both")
    if args.team_size is not None:
        return args.team_size, args.team_size
    n = args.defenders if args.defenders is not None else 10
    m = args.intruders if args.intruders is not None else n
    return n, m


#: The options of ``simulate`` that write a file.
_OUTPUTS = ("render", "render_3d", "animate", "view", "trajectory", "save_scenario")


def _check_outputs(args: argparse.Namespace) -> None:
    from perimeter_defense.plotting.animation import check_animation_path, check_fps
    from perimeter_defense.plotting.html_view import check_view_path

    seen: dict[Path, str] = {}
    for dest in _OUTPUTS:  # one file written twice keeps only the last: which is a guess
        value = getattr(args, dest, None)
        if value is None:
            continue
        option, target = f"--{dest.replace('_', '-')}", Path(value).resolve()
        if target in seen:
            raise PerimeterDefenseError(
                f"{seen[target]} and {option} both write {str(value)!r}; give each its own file"
            )
        seen[target] = option
    check_fps(args.fps)
    check_output_suffix(args.render, ".png", "--render")
    check_output_suffix(args.render_3d, ".png", "--render-3d")
    if args.animate:
        check_animation_path(args.animate, args.size)
        check_output_file(args.animate, "--animate")
    if args.view:
        check_view_path(args.view)
        check_output_file(args.view, "--view")
    if args.trajectory:
        if Path(args.trajectory).suffix.lower() not in (".npz", ".csv"):
            raise PerimeterDefenseError(
                f"--trajectory expects a .npz or .csv file; got {args.trajectory!r}"
            )
        check_output_file(args.trajectory, "--trajectory")


def _make_policy(args: argparse.Namespace):
    from perimeter_defense.policies.registry import make_policy, policy_spec, split_spec

    name, _ = split_spec(args.policy)
    negotiate = args.negotiate or args.policy != name
    if args.checkpoint is None:
        return make_policy(name, negotiate=negotiate)
    if not policy_spec(name).learned:
        raise PerimeterDefenseError(
            f"--checkpoint applies to the learned policies, not --policy {name}"
        )
    return make_policy(name, negotiate=negotiate, checkpoint=args.checkpoint)


def run_simulate(args: argparse.Namespace) -> int:
    _check_outputs(args)
    if args.replay is not None:
        return _replay(args)
    from perimeter_defense.experiments.recording import play_recorded
    from perimeter_defense.policies.registry import policy_spec
    from perimeter_defense.policies.rollout import play
    from perimeter_defense.sim.scenarios import load_scenario, sample_scenario, save_scenario

    # no --replan-every: the policy's own interval (the registry's)
    rules = build_rules(
        args, replan_every=args.replan_every or policy_spec(args.policy).replan_every
    )
    config = rules.game
    policy = _make_policy(args)
    if args.scenario is not None:
        if args.team_size is not None or args.defenders is not None or args.intruders is not None:
            raise PerimeterDefenseError(
                "--scenario fixes the team sizes; drop --team-size/--defenders"
            )
        scenario = load_scenario(args.scenario)
        if args.games != 1:
            raise PerimeterDefenseError("--scenario plays one game; drop --games")
    else:
        n, m = _team_sizes(args)
        scenario = sample_scenario(n, m, seed=args.seed, games=args.games, config=rules.scenario)
    if args.save_scenario:
        save_scenario(scenario, args.save_scenario)
    _announce(args, scenario, config, policy_name=_policy_name(args))
    terminal = not args.no_progress and sys.stderr.isatty()
    wants_pictures = bool(args.render or args.render_3d or args.animate or args.view)
    trajectory = None
    record = _record(args, rules, scenario)
    meta = {
        "policy": args.policy,
        "seed": args.seed,
        "defenders": scenario.n_defenders,
        "intruders": scenario.n_intruders,
        "rules": rules.options(),
        "defender_dynamics": rules.game.defender_dynamics,
        **{k: record[k] for k in ("preset", "negotiate", "seeds")},
    }
    if wants_pictures or args.trajectory:
        result, trajectory = play_recorded(
            scenario,
            policy,
            config,
            rules.perception,
            seed=args.seed,
            games=args.trajectory_games if args.trajectory else "first",
            progress=terminal and not args.json,
            meta=meta,
        )
    else:
        result = play(
            scenario,
            policy,
            config,
            rules.perception,
            seed=args.seed,
            progress=terminal and not args.json,
        )
    dt = float(scenario.overrides.get("dt", config.dt))  # a scenario file may fix dt
    summary = _rounded(result.summary(), dt)
    summary.update(
        policy=args.policy,
        defenders=scenario.n_defenders,
        intruders=scenario.n_intruders,
        radius=float(scenario.radius),
        seed=args.seed,
        **record,
    )
    if trajectory is not None:
        if args.trajectory:
            trajectory.save(args.trajectory)
        _draw(args, trajectory, f"{args.policy}: {summary['defenders']} vs {summary['intruders']}")
    if args.json:
        print(json.dumps(summary))
    else:
        print(_format_summary(summary))
    return 0


def _policy_name(args: argparse.Namespace) -> str:
    from perimeter_defense.policies.registry import split_spec

    return split_spec(args.policy)[0]


def _record(args: argparse.Namespace, rules: Any, scenario: Any) -> dict[str, Any]:
    """What the run was: the preset, the hand protocol, the dynamics, every rule and seed."""
    from perimeter_defense.policies.registry import split_spec

    name, negotiate = split_spec(args.policy)
    options = rules.options()
    options.update(scenario.overrides)  # a scenario file may fix dt, speeds, capture radius
    return {
        "preset": args.preset or "default",
        "negotiate": bool(args.negotiate or negotiate),
        "seeds": [args.seed + k for k in range(scenario.games)] if not args.scenario else [],
        "scenario_file": args.scenario,
        "checkpoint": args.checkpoint,
        "rules": {**options, **rules.extra_options()},
    }


def _announce(args: argparse.Namespace, scenario: Any, config: Any, policy_name: str) -> None:
    """The one-line estimate of a run projected over a minute or a gigabyte."""
    from dataclasses import replace

    from perimeter_defense.sim.bounds import check_game_size, estimate_run, game_steps

    dt = float(scenario.overrides.get("dt", config.dt))
    speed = float(scenario.overrides.get("speed_ratio", config.intruder_speed))
    t_max = config.t_max if config.t_max is not None else 20 * scenario.radius / speed
    # the game checks its size too; a run refused there must not be announced first
    check_game_size(scenario.n_defenders, scenario.n_intruders, t_max, replace(config, dt=dt))
    steps = game_steps(t_max, dt)
    recorded = 0
    if args.trajectory:
        recorded = scenario.games if args.trajectory_games == "all" else 1
    elif args.render or args.render_3d or args.animate or args.view:
        recorded = 1
    estimate = estimate_run(
        policy_name,
        scenario.n_defenders,
        scenario.n_intruders,
        steps,
        games=scenario.games,
        recorded_games=recorded,
        replan_every=config.replan_every,
    )
    announce(
        f"{plural(scenario.games, 'game')} of {scenario.n_defenders:,} vs"
        f" {scenario.n_intruders:,}, up to {steps:,} steps",
        estimate,
    )


def _rounded(summary: dict[str, Any], dt: float) -> dict[str, Any]:
    """Times rounded to the game's resolution (``6.64``, not ``6.640000000000001``)."""
    from perimeter_defense.sim.trajectory import time_decimals

    digits = time_decimals(dt)
    summary["time"] = round(summary["time"], digits)
    for game in summary["games"]:
        game["time"] = round(game["time"], digits)
    return summary


def _draw(args: argparse.Namespace, trajectory: Any, heading: str) -> None:
    """The pictures of recorded game 0 that the options ask for."""
    if not (args.render or args.render_3d or args.animate or args.view):
        return
    from perimeter_defense import plotting

    history = trajectory.snapshots(0)
    events = plotting.events_from_trajectory(trajectory, 0)
    n_captures = sum(e.kind == "capture" for e in events)
    title = (
        f"{heading}, {plural(n_captures, 'capture')}, "
        f"{plural(len(events) - n_captures, 'intrusion')}"
    )
    radius = trajectory.radius
    if args.render:
        plotting.save_figure(
            plotting.plot_top_view(
                history[-1], radius, title=title, events=events, history=history
            ),
            args.render,
        )
    if args.render_3d:
        plotting.save_figure(
            plotting.plot_3d_view(history[-1], radius, title=title, events=events, history=history),
            args.render_3d,
        )
    if args.animate:
        plotting.save_animation(
            history,
            radius,
            args.animate,
            title=heading,
            fps=args.fps,
            size=args.size,
            events=events,
            progress=not args.no_progress and sys.stderr.isatty(),
        )
    if args.view:
        plotting.save_html_view(history, radius, args.view, title=heading, events=events)


#: Options of ``simulate`` that ``--replay`` honours: it draws a game already played.
_REPLAY_OPTIONS = {
    "replay",
    "json",
    "render",
    "render_3d",
    "animate",
    "fps",
    "size",
    "view",
    "no_progress",
    "config",
    "command",
}


def _replay(args: argparse.Namespace) -> int:
    from perimeter_defense.sim.trajectory import load_trajectory

    given: frozenset[str] = getattr(args, "given", frozenset())
    ignored = sorted(set(given) - _REPLAY_OPTIONS)
    if ignored:
        names = ", ".join(f"--{d.replace('_', '-')}" for d in ignored)
        raise PerimeterDefenseError(
            f"--replay draws a game already played, whose file fixes its policy, sizes and rules;"
            f" it cannot honour {names}: drop {'it' if len(ignored) == 1 else 'them'}"
        )
    try:
        trajectory = load_trajectory(args.replay)
    except PerimeterDefenseError as exc:
        raise PerimeterDefenseError(f"--replay: {exc}") from None
    meta = trajectory.meta
    n, m = trajectory.defenders.shape[2], trajectory.intruders.shape[2]
    heading = f"{meta.get('policy', 'replay')}: {n} vs {m}"
    _draw(args, trajectory, heading)
    kinds = trajectory.events.get("kind", ())
    games = trajectory.events.get("game", ())
    first = [int(k) for k, g in zip(kinds, games) if int(g) == int(trajectory.games[0])]
    summary = {
        "replay": args.replay,
        "policy": meta.get("policy"),
        "defenders": n,
        "intruders": m,
        "radius": trajectory.radius,
        "captures": first.count(0),
        "intrusions": first.count(1),
        "time": round(
            float(trajectory.time[0, int(trajectory.length[0]) - 1]),
            _digits(trajectory.dt),
        ),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"replayed game 0 of {args.replay}: {heading}, "
            f"{plural(summary['captures'], 'capture')}, "
            f"{plural(summary['intrusions'], 'intrusion')}, t = {summary['time']} s"
        )
    return 0


def _digits(dt: float) -> int:
    from perimeter_defense.sim.trajectory import time_decimals

    return time_decimals(dt)


def _format_rules(s: dict) -> str:
    """``  rules: preset default, negotiate off, ...``: enough to play the run again."""
    r = s["rules"]
    horizon = f"{r['t_max']:g} s" if r.get("t_max") is not None else "20 R / v_A"
    seeds = s["seeds"]
    if s.get("scenario_file"):
        origin = f"scenario file {s['scenario_file']}"
    else:
        origin = f"seeds {seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
    extra = ", ".join(
        f"{k} {v}"
        for k, v in r.items()
        if k not in ("scenario", "intruder_strategy", "replan_every", "dt", "capture_radius")
        and k not in ("speed_ratio", "t_max", "n_intruder_features", "defender_dynamics")
    )
    checkpoint = f", checkpoint {s['checkpoint']}" if s.get("checkpoint") else ""
    return (
        f"  rules: preset {s['preset']}, negotiate {'on' if s['negotiate'] else 'off'},"
        f" {s.get('dynamics', 'point')} defenders, {r['intruder_strategy']} intruders,"
        f" {r['scenario']} scenarios, dt {r['dt']:g} s, t_max {horizon},"
        f" speed ratio {r['speed_ratio']:g}, capture radius {r['capture_radius']:g} m,"
        f" replan every {r['replan_every']}, N_A^f {r['n_intruder_features']}"
        f"{', ' + extra if extra else ''}{checkpoint}; {origin}"
    )


def _format_summary(s: dict) -> str:
    games = len(s["games"])
    total = s["intruders"] * games
    frac = s["captures"] / total if total else 0.0
    lines = [
        f"policy {s['policy']}: {plural(s['defenders'], 'defender')} vs "
        f"{plural(s['intruders'], 'intruder')}, R = {s['radius']:.3f}, "
        f"{plural(games, 'game')} from seed {s['seed']}",
        _format_rules(s),
    ]
    if games > 1:
        lines.append("  game  seed  captures  intrusions  unresolved  steps  time (s)")
        for k, g in enumerate(s["games"]):
            lines.append(
                f"  {k:4d}  {s['seed'] + k:4d}  {g['captures']:8d}  {g['intrusions']:10d}  "
                f"{g['unresolved']:10d}  {g['steps']:5d}  {g['time']:8.2f}"
            )
        lines.append("  totals:")
    lines += [
        f"  captures   {s['captures']:6d}  ({frac:.1%} of intruders)",
        f"  intrusions {s['intrusions']:6d}",
        f"  unresolved {s['unresolved']:6d}",
        f"  steps {s['steps']}, simulated time {s['time']:.2f} s",
    ]
    return "\n".join(lines)
