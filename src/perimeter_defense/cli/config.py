"""``--config FILE``: options of any command from a TOML or JSON file.

A config file is a table whose keys are a command's long option names (``team-size`` or
``team_size``); its values are what the command line would take (lists as lists or as
``"10,20"``, switches as ``true``/``false``). Options on the command line override it. The run
files the package writes are config files too, so a run replays from its own record:

- ``evaluate``'s ``config.json`` (the resolved sweep, ``"evaluation"`` and ``"run"`` tables);
- ``train``'s ``config.json`` (the recipe, ``"train_config"``, and the dataset);
- ``reproduce``'s ``reproduce.json`` (its ``"config"``).

Any key the command does not know is an error naming the key.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from perimeter_defense.cli.arguments import suggest_option
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.reading import DuplicateKeyError, read_input_text, shorten, unique_keys

#: Keys of the files run records hold that follow from the other keys (ignored on replay).
_DERIVED_EVALUATE = ("game", "perception", "scenario")
_DERIVED_TRAIN = (
    "format",
    "model_config",
    "feature_config",
    "perception",
    "team_sizes",
    "data_sha256",
    "train_samples",
)


def find_config(argv: Sequence[str]) -> str | None:
    """The value of ``--config`` in ``argv``, if any (the last one wins)."""
    found = None
    for k, item in enumerate(argv):
        if item == "--config" and k + 1 < len(argv):
            found = argv[k + 1]
        elif item.startswith("--config="):
            found = item.partition("=")[2]
    return found


def read_table(path: str) -> dict[str, Any]:
    """The top-level table of a ``.toml`` or ``.json`` file."""
    file = Path(path)
    suffix = file.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise PerimeterDefenseError(f"--config expects a .toml or .json file; got {path!r}")
    text = read_input_text(file, "--config file")
    try:
        if suffix == ".json":
            data = json.loads(text, object_pairs_hook=unique_keys)
        else:
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                import tomli as tomllib  # type: ignore[no-redef]
            data = tomllib.loads(text)
    except DuplicateKeyError as exc:  # before ValueError, which it is
        raise PerimeterDefenseError(f"--config {path!r}: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise PerimeterDefenseError(
            f"--config {path!r} is not valid {suffix[1:]}: {shorten(exc)}"
        ) from None
    except RecursionError:
        raise PerimeterDefenseError(f"--config {path!r} is nested too deeply") from None
    if not isinstance(data, dict):
        raise PerimeterDefenseError(f"--config {path!r} must hold a table of options")
    return data


def run_record_options(command: str, data: dict[str, Any]) -> dict[str, Any]:
    """Flat options from a run record the package wrote; other tables pass through."""
    if command == "evaluate" and "sweeps" in data:
        raise PerimeterDefenseError(
            "this config.json holds several sweeps (written by reproduce); "
            "replay the run with reproduce --config reproduce.json"
        )
    if command == "evaluate" and isinstance(data.get("evaluation"), dict):
        return _evaluate_options(data)
    if command == "train" and isinstance(data.get("train_config"), dict):
        return _train_options(data)
    if command == "reproduce" and isinstance(data.get("config"), dict) and "timings" in data:
        return _reproduce_options(data["config"])
    return data


def _evaluate_options(data: dict[str, Any]) -> dict[str, Any]:
    from perimeter_defense.policies.registry import policy_spec

    unknown = set(data) - {"evaluation", "run", *_DERIVED_EVALUATE}
    if unknown:
        raise PerimeterDefenseError(f"unknown key {shown(sorted(unknown)[0])} in config")
    options = dict(data["evaluation"])
    if "scenario" in options:
        options["scenario_family"] = options.pop("scenario")
    replan = options.get("replan_every")
    if isinstance(replan, dict):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in replan.values()):
            raise PerimeterDefenseError(
                f"evaluation replan_every must map policies to step counts; got {shown(replan)}"
            )
        policies = options.get("policies", list(replan))
        if not isinstance(policies, list) or not all(isinstance(p, str) for p in policies):
            raise PerimeterDefenseError(
                f"evaluation policies must be a list of names; got {shown(policies)}"
            )
        defaults = {p: policy_spec(p).replan_every for p in policies}
        if replan == defaults:
            options.pop("replan_every")
        elif len(set(replan.values())) == 1:
            options["replan_every"] = next(iter(replan.values()))
        else:
            raise PerimeterDefenseError(
                f"replan_every {replan} differs by policy, which --replan-every cannot give"
            )
    checkpoints = _table(options.pop("checkpoints", None) or {}, "evaluation checkpoints")
    if checkpoints:
        options["checkpoint"] = [f"{k}={v}" for k, v in checkpoints.items()]
    run = _table(data.get("run") or {}, "run")
    options.update({k: v for k, v in run.items() if v is not None})
    return options


def _table(value: Any, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise PerimeterDefenseError(f"{name} must be a table; got {shown(value)}")
    return value


def shown(value: Any) -> str:
    """``repr(value)`` cut to 80 characters, for messages."""
    return shorten(repr(value))


def _train_options(data: dict[str, Any]) -> dict[str, Any]:
    from perimeter_defense.learn.training import TrainConfig

    unknown = set(data) - {"train_config", "data", *_DERIVED_TRAIN}
    if unknown:
        raise PerimeterDefenseError(f"unknown key {shown(sorted(unknown)[0])} in config")
    recipe = dict(data["train_config"])
    defaults = TrainConfig()
    for fixed in ("lr_min", "beta1", "beta2"):
        if fixed in recipe and recipe.pop(fixed) != getattr(defaults, fixed):
            raise PerimeterDefenseError(f"train_config {fixed} differs from the default")
    if "payoff_feature" in recipe:
        value = recipe.pop("payoff_feature")
        if not isinstance(value, bool):
            raise PerimeterDefenseError(
                f"train_config payoff_feature must be true or false; got {shown(value)}"
            )
        recipe["positions_only"] = not value
    if "data" in data:
        recipe["data"] = data["data"]
    return recipe


def _reproduce_options(config: dict[str, Any]) -> dict[str, Any]:
    from dataclasses import asdict

    from perimeter_defense.experiments.report import sized_config

    mode = config.get("mode", "quick")
    seed = config.get("seed", 0)
    preset = config.get("preset", "default")
    stored = json.loads(json.dumps(config))
    for sizes in (None, config.get("sizes")):
        for trials in (None, config.get("trials")):
            try:
                candidate = sized_config(mode, sizes=sizes, trials=trials, seed=seed, preset=preset)
            except (PerimeterDefenseError, TypeError):
                continue
            if json.loads(json.dumps(asdict(candidate))) == stored:
                options: dict[str, Any] = {mode: True, "seed": seed}
                if preset != "default":
                    options["preset"] = preset
                if sizes is not None:
                    options["sizes"] = sizes
                if trials is not None:
                    options["trials"] = trials
                return options
    raise PerimeterDefenseError(
        "reproduce.json holds settings that --quick/--full, --sizes, --trials, --seed and "
        "--preset cannot give"
    )


def config_defaults(parser: argparse.ArgumentParser, command: str, path: str) -> dict[str, Any]:
    """The parser defaults a config file sets: ``dest -> value``, each checked as the
    command line would check it."""
    data = run_record_options(command, read_table(path))
    actions = {
        opt[2:]: action
        for action in parser._actions
        for opt in action.option_strings
        if opt.startswith("--")
    }
    out: dict[str, Any] = {}
    seen: dict[str, Any] = {}
    for key, value in data.items():
        name = str(key).replace("_", "-")
        if name in seen:  # team-size and team_size are one option: which one wins is a guess
            raise PerimeterDefenseError(
                f"{path!r} gives --{shorten(name)} twice, as {shown(seen[name])} and {shown(key)}"
            )
        seen[name] = key
        action = actions.get(name)
        if action is None or name in ("config", "help"):
            raise PerimeterDefenseError(
                f"unknown key {shown(key)} in {path!r}: {command} has no option"
                f" --{shorten(name)}{suggest_option(parser, f'--{name}')}"
            )
        if value is None:
            continue
        out[action.dest] = _convert(action, name, value)
    return out


def _convert(action: argparse.Action, name: str, value: Any) -> Any:
    option = f"--{name}"
    if action.nargs == 0:  # a switch
        if not isinstance(value, bool):
            raise PerimeterDefenseError(
                f"{option} is a switch: give true or false; got {shown(value)}"
            )
        if isinstance(action, argparse._StoreFalseAction):
            return not value
        return value
    if isinstance(action, argparse._AppendAction):
        if isinstance(value, dict):  # checkpoint = {gnn = "a.pt"} -> ["gnn=a.pt"]
            value = [f"{k}={v}" for k, v in value.items()]
        items = value if isinstance(value, list) else [value]
        return [_one(action, option, item) for item in items]
    if action.nargs in ("+", "*"):
        items = value if isinstance(value, list) else [value]
        if getattr(action, "flatten", False):
            return tuple(v for item in items for v in _one(action, option, item))
        return [_one(action, option, item) for item in items]
    if isinstance(value, list):
        raise PerimeterDefenseError(f"{option} takes one value; got the list {shown(value)}")
    return _one(action, option, value)


def _one(action: argparse.Action, option: str, value: Any) -> Any:
    if isinstance(value, bool | dict | list):
        raise PerimeterDefenseError(f"{option}: unexpected value {shown(value)}")
    text = repr(value) if isinstance(value, float) and math.isfinite(value) else str(value)
    converted: Any = text
    if action.type is not None:
        try:
            converted = action.type(text)  # type: ignore[operator]
        except (argparse.ArgumentTypeError, ValueError) as exc:
            raise PerimeterDefenseError(f"{option}: {shorten(exc, 200)}") from None
    if action.choices is not None and converted not in action.choices:
        choices = ", ".join(map(str, action.choices))
        raise PerimeterDefenseError(
            f"{option}: invalid choice {shown(value)}; choose one of {choices}"
        )
    return converted
