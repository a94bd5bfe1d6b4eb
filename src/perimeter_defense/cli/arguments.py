"""Argument types and option groups shared by several commands, and the configurations
built from them."""

from __future__ import annotations

import argparse
import os
import re
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from perimeter_defense.errors import PerimeterDefenseError


def _shown(text: str) -> str:
    from perimeter_defense.reading import shorten

    return repr(shorten(text))


def _int_at_least(text: str, low: int, kind: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a {kind} integer, got {_shown(text)}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected a {kind} integer, got {_shown(text)}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "positive")


def non_negative_int(text: str) -> int:
    return _int_at_least(text, 0, "non-negative")


def seed_int(text: str) -> int:
    """Argument type of every ``--seed``: an integer in ``[0, MAX_SEED]`` (below 2**63)."""
    from perimeter_defense.sim.bounds import MAX_SEED

    value = _int_at_least(text, 0, "non-negative")
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed below 2**63, got {_shown(text)}")
    return value


def worker_count(text: str) -> int:
    """Argument type of ``--workers``: an integer in ``[1, MAX_WORKERS]``."""
    from perimeter_defense.backends import MAX_WORKERS

    value = positive_int(text)
    if value > MAX_WORKERS:
        raise argparse.ArgumentTypeError(
            f"expected at most {MAX_WORKERS:,} worker processes, got {_shown(text)}"
        )
    return value


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {_shown(text)}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {_shown(text)}")
    return value


def name_item(text: str) -> str:
    if not text:
        raise argparse.ArgumentTypeError("expected a name, got an empty one")
    return text


def list_of(item: Callable[[str], Any]) -> Callable[[str], tuple[Any, ...]]:
    """Argument type of one list word: ``"10,20"`` -> ``(10, 20)``."""

    def parse(text: str) -> tuple[Any, ...]:
        parts = [part.strip() for part in text.split(",")]
        if text.strip().endswith(",") or any(not part for part in parts[:-1]):
            raise argparse.ArgumentTypeError(f"empty item in the list {_shown(text)}")
        return tuple(item(part) for part in parts if part)

    parse.__name__ = getattr(item, "__name__", "item")
    return parse


class ListAction(argparse.Action):
    """A list option that takes ``A,B``, ``A B`` or both (``A,B C``), flattened."""

    flatten = True

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # type: ignore[override]
        setattr(namespace, self.dest, tuple(v for part in values for v in part))


def add_list_option(
    group: Any,
    name: str,
    item: Callable[[str], Any],
    default: Sequence[Any] | None,
    metavar: str,
    help: str,
) -> None:
    """``name`` takes a list as ``A,B`` or ``A B`` (one syntax for every command)."""
    group.add_argument(
        name,
        type=list_of(item),
        nargs="+",
        action=ListAction,
        default=tuple(default) if default is not None else None,
        metavar=metavar,
        help=re.sub(r"( \(default: [^)]*\))?$", r", as A,B or A B\1", help, count=1),
    )


def _rule_options() -> dict[str, dict[str, Any]]:
    """The options of the game's rules, each declared once: flag -> ``add_argument`` keywords.
    Defaults stay None, so a preset's values apply unless an option is given; the help shows
    the value each option takes under the default preset."""
    from perimeter_defense.sim.game import INTRUDER_STRATEGIES
    from perimeter_defense.sim.scenarios import SCENARIOS

    return {
        "--intruder-strategy": dict(
            choices=INTRUDER_STRATEGIES, help="intruders' strategy (default: matched)"
        ),
        "--scenario-family": dict(
            choices=tuple(SCENARIOS),
            help="initial configurations (default: paper; annulus under --preset calibrated)",
        ),
        "--dt": dict(type=finite_float, help="time step in s (default: 0.01)"),
        "--capture-radius": dict(type=finite_float, help="capture radius eps in m (default: 0.02)"),
        "--speed-ratio": dict(type=finite_float, help="nu = v_A / v_D (default: 1)"),
        "--t-max": dict(type=finite_float, help="horizon in s (default: 20 R / v_A)"),
        "--defender-dynamics": dict(
            choices=("point", "quadrotor"),
            help="ideal points on the dome, or RotorPy quadrotors tracking them "
            "(needs the robot extra; default: point)",
        ),
        "--n-intruder-features": dict(
            type=positive_int, help="N_A^f, intruders sensed per defender (default: 10)"
        ),
    }


def add_rule_options(group: Any, *flags: str) -> None:
    """Add the named rule options (:func:`_rule_options`) to ``group``."""
    options = _rule_options()
    for flag in flags:
        group.add_argument(flag, default=None, **options[flag])


def add_game_options(parser: argparse.ArgumentParser) -> None:
    """Rules of the game and the scenario family, shared by simulate, evaluate, generate."""
    g = parser.add_argument_group("game")
    add_preset_option(g)
    add_rule_options(
        g,
        "--intruder-strategy",
        "--scenario-family",
        "--dt",
        "--capture-radius",
        "--speed-ratio",
        "--t-max",
        "--defender-dynamics",
    )
    from perimeter_defense.policies.registry import POLICIES, policy_spec

    own = ", ".join(f"{name} {policy_spec(name).replan_every}" for name in POLICIES)
    g.add_argument(
        "--replan-every",
        type=positive_int,
        default=None,
        help="re-run the policy every this many steps and at every event (default: each "
        f"policy's own: {own})",
    )


def add_execution_options(parser: argparse.ArgumentParser, same: str) -> None:
    """Where the jobs run: ``--backend``, ``--workers``, ``--address``, ``--no-progress``."""
    from perimeter_defense.backends import BACKENDS

    run = parser.add_argument_group("execution")
    run.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help=f"local process pool or a Ray cluster; {same} (default: local)",
    )
    run.add_argument(
        "--workers",
        type=worker_count,
        default=None,
        help="processes (local) or CPUs of a local Ray (default: every core)",
    )
    run.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join, e.g. ray://host:10001 (default: a local Ray)",
    )
    run.add_argument(
        "--no-progress",
        action="store_true",
        help="hide the progress bar (shown only on a terminal)",
    )


def add_overwrite_option(parser: Any, replaces: str) -> None:
    """``--overwrite``: replace another run's results in the output folder (else refused)."""
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help=f"replace {replaces} (default: refused; a rerun with the same settings resumes)",
    )


def add_negotiate_option(parser: Any) -> None:
    """``--negotiate``: add each decentralised policy's negotiated variant to the list."""
    parser.add_argument(
        "--negotiate",
        action="store_true",
        help="also play every decentralised policy with the hand-written negotiation"
        " (NAME+negotiate rows beside NAME; default: off)",
    )


def with_negotiated(policies: Sequence[str]) -> tuple[str, ...]:
    """``policies`` and, after them, ``NAME+negotiate`` for each decentralised one."""
    from perimeter_defense.policies.negotiated import NEGOTIATE_SUFFIX
    from perimeter_defense.policies.registry import is_known, policy_spec

    out = list(policies)
    for name in policies:
        if is_known(name) and policy_spec(name).negotiable and not name.endswith(NEGOTIATE_SUFFIX):
            spec = f"{name}{NEGOTIATE_SUFFIX}"
            if spec not in out:
                out.append(spec)
    return tuple(out)


def add_preset_option(group: Any) -> None:
    """``--preset NAME``: a named bundle of scenario and game settings."""
    from perimeter_defense.sim.presets import PRESETS

    group.add_argument(
        "--preset",
        default=None,
        choices=tuple(PRESETS),
        help="named scenario and game settings; options given override it (README: presets;"
        " default: default)",
    )


#: Game options on the command line -> rule option names of
#: :class:`~perimeter_defense.sim.rules.Rules`.
GAME_OPTIONS = {
    "intruder_strategy": "intruder_strategy",
    "scenario_family": "scenario",
    "dt": "dt",
    "capture_radius": "capture_radius",
    "speed_ratio": "speed_ratio",
    "t_max": "t_max",
    "replan_every": "replan_every",
    "defender_dynamics": "defender_dynamics",
    "n_intruder_features": "n_intruder_features",
}


def build_rules(args: argparse.Namespace, **overrides: Any):
    """The one place command-line game options become :class:`Rules` (validated here)."""
    from perimeter_defense.sim.rules import Rules

    options = {
        rule: getattr(args, option)
        for option, rule in GAME_OPTIONS.items()
        if getattr(args, option, None) is not None
    }
    try:
        return Rules.from_options(preset=getattr(args, "preset", None), **{**options, **overrides})
    except PerimeterDefenseError as exc:
        raise PerimeterDefenseError(user_message(str(exc))) from None


#: Internal field names in library messages -> the options a user typed.
_OPTION_NAMES = {
    "intruder_speed": "--speed-ratio",
    "speed_ratio": "--speed-ratio",
    "capture_radius": "--capture-radius",
    "replan_every": "--replan-every",
    "t_max": "--t-max",
    "n_intruder_features": "--n-intruder-features",
    "dt": "--dt",
}


_LONG_QUOTED = re.compile(r"'[^'\n]{200,}'|\"[^\"\n]{200,}\"")
#: Longest message printed; a value quoted in it is cut to 200 characters first (a path
#: stays whole; the readers cut the values they quote to 80).
MAX_MESSAGE_CHARS = 600


def user_message(message: str) -> str:
    """A library message in the user's words: option names, plain numbers, no value quoted at
    length (a 10 MB string in a config file is not echoed)."""
    from perimeter_defense.reading import shorten

    message = _LONG_QUOTED.sub(lambda m: repr(shorten(m.group(0)[1:-1], 200)), message)
    message = " ".join(shorten(message, MAX_MESSAGE_CHARS).split("\n"))
    message = plain_numbers(message)
    for field, option in _OPTION_NAMES.items():
        message = re.sub(rf"(?<![\w-]){field}=", f"{option} ", message)
        message = re.sub(rf"^{field}(?![\w])", option, message)
    return re.sub(r"(?<![\w-])intruder_speed(?![\w])", "--speed-ratio", message)


def plain_numbers(message: str) -> str:
    """``np.float64(2.0)`` -> ``2.0``; floats shortened to 12 significant digits."""
    message = re.sub(r"np\.(?:float|int|uint|bool_?)\d*\(([^()]*)\)", r"\1", message)
    return re.sub(
        r"(?<![\w.])-?\d+\.\d{13,}(?:e-?\d+)?",
        lambda m: f"{float(m.group(0)):.12g}",
        message,
    )


def build_game_config(args: argparse.Namespace):
    """The game rules of the command line."""
    return build_rules(args).game


def build_scenario_config(args: argparse.Namespace):
    """The scenario family of the command line."""
    return build_rules(args).scenario


def check_output_suffix(path: str | None, suffix: str, option: str) -> None:
    """Refuse an output file of the wrong kind, or one that cannot be written, before any work.

    The file's folder must exist (a typo in it is an error, not a new folder) and be writable.
    """
    if path is None:
        return
    if Path(path).suffix.lower() != suffix:
        raise PerimeterDefenseError(f"{option} expects a {suffix} file; got {path!r}")
    check_output_file(path, option)


def check_output_file(path: str | os.PathLike, option: str) -> None:
    """Refuse an output file whose folder is missing or not writable, or that is a folder."""
    path = Path(path)
    if path.is_dir():
        raise PerimeterDefenseError(f"{option} {str(path)!r} is a folder, not a file")
    folder = path.parent
    if not folder.exists():
        raise PerimeterDefenseError(f"{option}: folder {str(folder)!r} does not exist")
    check_output_folder(folder, option)


def check_output_folder(folder: str | Path, option: str) -> None:
    """Refuse an output folder that is a file, sits below one, or cannot be written into
    (probed by creating and removing a file, which also catches read-only file systems)."""
    for parent in (Path(folder), *Path(folder).parents):
        if parent.exists():
            if not parent.is_dir():
                kind = "a file" if parent.is_file() else "not a folder (a FIFO, device or socket)"
                raise PerimeterDefenseError(
                    f"{option}: cannot write into {str(folder)!r}: {str(parent)!r} is {kind}"
                )
            try:
                fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=parent)
            except OSError as exc:
                raise PerimeterDefenseError(
                    f"{option}: cannot write into {str(folder)!r}: {exc.strerror}"
                ) from None
            os.close(fd)
            os.unlink(probe)
            return


def plural(count: int, word: str) -> str:
    """``1 game``, ``2 games``."""
    return f"{count} {word}{'' if count == 1 else 's'}"


class _Recording(argparse.Namespace):
    """A namespace that records which destinations parsing sets to a new value."""

    def __init__(self, **values: Any) -> None:
        object.__setattr__(self, "set_dests", set())
        super().__init__(**values)
        self.set_dests.clear()

    def __setattr__(self, name: str, value: Any) -> None:
        if getattr(self, name, None) is not value:
            self.set_dests.add(name)
        super().__setattr__(name, value)


def explicit_dests(parser: argparse.ArgumentParser, argv: Sequence[str]) -> frozenset[str]:
    """The destinations of the options ``argv`` gives (defaults left out), for a command whose
    mode cannot honour some options (``simulate --replay``). ``argv`` has already parsed."""
    import copy

    # every destination starts at its default, so parsing sets only what argv gives
    namespace = _Recording(**{a.dest: copy.copy(a.default) for a in parser._actions})
    parser.parse_known_args(list(argv), namespace)
    return frozenset(namespace.set_dests)


def suggest_option(parser: argparse.ArgumentParser, word: str) -> str:
    """``"; did you mean --team-size?"`` for a misspelled option ``word``, or ``""``."""
    import difflib

    name = word.partition("=")[0]
    if not name.startswith("-"):
        return ""
    known = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    return f"; did you mean {close[0]}?" if close else ""


def announce(what: str, estimate: Any) -> None:
    """One line on stderr before a run projected over a minute or a gigabyte."""
    import sys

    from perimeter_defense.sim.bounds import describe

    if estimate.worth_announcing:
        print(f"perimeter-defense: {what}: {describe(estimate)} at most", file=sys.stderr)


def check_sweep(args: argparse.Namespace, config: Any) -> None:
    """Bounds, the output folder and the estimate of a sweep (``evaluate``, its
    ``EvaluationConfig``): games in all, projected cost."""
    from perimeter_defense.experiments.evaluation import EVALUATE_LOCK, check_sweep_folder
    from perimeter_defense.experiments.results import RESULTS_LOG, ResultsLog
    from perimeter_defense.io import exclusive_lock
    from perimeter_defense.policies.registry import policy_spec
    from perimeter_defense.sim.bounds import (
        MAX_AGENTS,
        Estimate,
        check_sweep_size,
        estimate_run,
        game_steps,
    )

    policies, sizes, trials = args.policies, args.sizes, args.trials
    check_sweep_size(trials, len(policies) * len(sizes) * trials)
    for n in sizes:
        if n > MAX_AGENTS:
            raise PerimeterDefenseError(
                f"--sizes {n:,} exceeds the limit of {MAX_AGENTS:,} agents per side"
            )
    rules = build_rules(args, replan_every=args.replan_every or 1)
    cores = args.workers or os.cpu_count() or 1
    total = Estimate(0.0, 0.0)
    for n in sizes:
        radius = args.radius or (n / rules.scenario.default_team_size) ** 0.5
        steps = game_steps(rules.game.horizon(radius), rules.game.dt)
        for policy in policies:
            every = args.replan_every or policy_spec(policy).replan_every
            game = estimate_run(policy.partition("+")[0], n, n, steps, replan_every=every)
            # the workers play one game each at a time
            total = total + Estimate(game.seconds * trials / cores, game.memory_bytes * cores)
    log = Path(args.out) / RESULTS_LOG if getattr(args, "out", None) else None
    if log is not None and log.exists():
        ResultsLog(log, repair=False)  # a damaged log is refused before any estimate
    if not args.overwrite:  # so is another sweep's folder (evaluate removes it under its lock)
        check_sweep_folder(config, args.out)
    if getattr(args, "out", None) and (Path(args.out) / EVALUATE_LOCK).exists():
        # a folder another sweep is writing into is refused before the estimate, not after;
        # the sweep takes the lock for itself when it starts
        with exclusive_lock(Path(args.out) / EVALUATE_LOCK, str(args.out)):
            pass
    announce(f"{len(policies) * len(sizes) * trials:,} games", total)
