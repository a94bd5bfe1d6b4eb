"""Command-line interface: parses arguments and calls library functions, nothing more.

Every subcommand is a pair ``add_<name>(subparsers)`` / ``run_<name>(args)``, one module per
group of commands (``simulate``, ``experiments``, ``learning``, ``dagger``, ``finetune``),
listed in :data:`COMMANDS`; shared option groups live in :mod:`~perimeter_defense.cli.arguments`. A
:class:`PerimeterDefenseError` (bad input) becomes a one-line message on stderr and exit
code 2; no traceback is shown for a user mistake.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from perimeter_defense.cli.arguments import (
    check_output_folder,
    check_output_suffix,
    explicit_dests,
    suggest_option,
    user_message,
)
from perimeter_defense.cli.config import config_defaults, find_config
from perimeter_defense.cli.dagger import add_dagger, run_dagger
from perimeter_defense.cli.experiments import (
    add_benchmark,
    add_demo,
    add_evaluate,
    add_reproduce,
    run_benchmark,
    run_demo,
    run_evaluate,
    run_reproduce,
)
from perimeter_defense.cli.finetune import add_finetune, run_finetune
from perimeter_defense.cli.learning import add_generate, add_train, run_generate, run_train
from perimeter_defense.cli.simulate import add_simulate, run_simulate
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.reading import shorten

Command = tuple[Callable[[argparse._SubParsersAction], None], Callable[[argparse.Namespace], int]]

#: Subcommands in the order ``--help`` lists them.
COMMANDS: dict[str, Command] = {
    "simulate": (add_simulate, run_simulate),
    "benchmark": (add_benchmark, run_benchmark),
    "demo": (add_demo, run_demo),
    "evaluate": (add_evaluate, run_evaluate),
    "reproduce": (add_reproduce, run_reproduce),
    "generate": (add_generate, run_generate),
    "train": (add_train, run_train),
    "dagger": (add_dagger, run_dagger),
    "finetune": (add_finetune, run_finetune),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {user_message(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="perimeter-defense",
        description="Decentralized multi-agent perimeter defense on a hemisphere.",
    )
    from perimeter_defense import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (add, _) in COMMANDS.items():
        add(sub)
        sub.choices[name].add_argument(
            "--config",
            default=None,
            metavar="FILE",
            help="TOML or JSON file of options, keys the long option names; the command line "
            "overrides it; a run's own config.json replays it (default: none)",
        )
    return parser


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    actions = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return next(actions).choices[command]


def _apply_config(parser: argparse.ArgumentParser, argv: Sequence[str]) -> dict[str, Any]:
    """Make a ``--config`` file's options the defaults of its command's parser; returns them."""
    path = find_config(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if path is None or command not in COMMANDS:
        return {}
    sub = _subparser(parser, command)
    try:
        values = config_defaults(sub, command, path)
    except PerimeterDefenseError as exc:
        sub.error(user_message(str(exc)))
    except OSError as exc:
        sub.error(f"--config {path!r}: {exc.strerror or exc}")
    sub.set_defaults(**values)
    for action in sub._actions:
        if action.required and action.dest in values:
            action.required = False
    return values


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """The parsed command line; an unknown option is refused with the closest known one, and
    ``args.given`` holds the destinations the command line or the config file set."""
    config = _apply_config(parser, argv)
    args, extras = parser.parse_known_args(argv)
    sub = _subparser(parser, args.command)
    if extras:
        sub.error(f"unrecognized arguments: {' '.join(extras)}{suggest_option(sub, extras[0])}")
    rest = argv[argv.index(args.command) + 1 :]
    args.given = explicit_dests(sub, rest) | set(config)
    args.argv = list(argv)  # the command line as given, for the records runs keep
    return args


def _say(message: str) -> None:
    """One line on stderr, unless stderr is gone too."""
    with contextlib.suppress(BrokenPipeError):
        print(message, file=sys.stderr)


def closed_pipe() -> int:
    """The reader of stdout went away (``| head``): end quietly, as git does, with 141
    (128 + SIGPIPE); stdout goes to /dev/null so that nothing fails at exit."""
    with contextlib.suppress(OSError, ValueError, AttributeError, io.UnsupportedOperation):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return 141


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parse(parser, argv)
    try:
        # every command's output folder is checked before any work starts
        if getattr(args, "out", None):
            check_output_folder(args.out, "--out")
        if getattr(args, "save_scenario", None):
            check_output_suffix(args.save_scenario, ".json", "--save-scenario")
        return COMMANDS[args.command][1](args)
    except BrokenPipeError:
        return closed_pipe()
    except PerimeterDefenseError as exc:
        _say(f"perimeter-defense {args.command}: error: {user_message(str(exc))}")
        return 2
    except OSError as exc:  # a file that cannot be read or written: the user's to fix
        where = f"{shorten(exc.filename)!r}: " if exc.filename else ""
        _say(f"perimeter-defense {args.command}: error: {where}{exc.strerror or exc}")
        return 2
    except KeyboardInterrupt:
        _say(f"perimeter-defense {args.command}: interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
