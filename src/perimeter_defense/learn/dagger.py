"""DAgger training of the coordination policies ``gnn`` and ``mlp`` (:mod:`.coordination`).

Round 0 records states of games played by the expert (its own previous plan as the
"previous target" input); round ``r >= 1`` records states of games played by the round
``r - 1`` network itself (closed loop, no negotiation, no rules), labels every state with the
expert's assignment and trains on the aggregate of all rounds (Ross, Gordon, Bagnell 2011).
Team sizes are mixed (the expert labels exactly at any N). The recipe is a
:class:`~perimeter_defense.learn.dagger_config.DaggerConfig`; the games follow its ``rules``.

A run folder holds ``config.json`` (the recipe), ``data-round<r>.npz`` (the states of each
round), ``model-round<r>.pt`` (each round's network, with its training history and the
checksums of the data it was trained on), ``log.json`` (every round's history) and
``log.txt`` (the same as text, with wall-clock times). Every file but ``log.txt`` is written
atomically (a temporary file in the folder, flushed to disk, renamed into place), and the run is
seeded throughout, so a run killed at any moment and started again ends with the very files an
uninterrupted run writes: a rerun keeps a round's data only when it is complete and well-formed
and a round's network only when it was trained on exactly the data now on disk, and rebuilds
the rest. One run at a time may use a folder.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_write_bytes, remove_stale_temporaries, run_folder_lock
from perimeter_defense.learn.coordination import (
    CoordConfig,
    CoordinationNetwork,
    coord_inputs,
    load_coord,
    save_coord,
)
from perimeter_defense.learn.coordination_inputs import (
    GAP_NONE,
    candidate_channels,
    label_states,
)
from perimeter_defense.learn.coordination_policy import CoordinationPolicy
from perimeter_defense.learn.coordination_training import by_group, group_tag, train_model
from perimeter_defense.learn.dagger_config import DaggerConfig
from perimeter_defense.learn.dagger_manifest import MANIFEST_FILE, RunManifest
from perimeter_defense.learn.wide_view import WIDE_CHANNELS
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.expert import ExpertPolicy
from perimeter_defense.reading import npz_arrays, read_input_bytes, read_json
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario

FIELDS = ("cand", "cmask", "cpos", "rot", "dxyz", "nbr", "nmask", "label", "gap", "arc", "game")
#: ... and, for a network with the wide view, the wide view of every defender.
WIDE_FIELDS = (*FIELDS, "wide")


def round_fields(config: DaggerConfig) -> tuple[str, ...]:
    """The arrays a round of ``config`` records per team size."""
    return WIDE_FIELDS if config.wide_view else FIELDS


RUN_FORMAT = "perimeter-defense/dagger-run-v1"
CONFIG_FILE = "config.json"
LOG_JSON = "log.json"
LOG_TEXT = "log.txt"
LOCK_FILE = ".dagger.lock"
#: Largest round of data read back; a round at the default sizes is a few megabytes.
MAX_ROUND_BYTES = 1 << 30
#: The expert re-plans every this many steps (and at every event) in round 0's games.
EXPERT_REPLAN_EVERY = 10


def data_name(r: int) -> str:
    return f"data-round{r}.npz"


def model_name(r: int) -> str:
    return f"model-round{r}.pt"


def run_files(config: DaggerConfig) -> list[str]:
    """Names of the files a run of ``config`` writes atomically into its folder."""
    rounds = range(config.rounds + 1)
    names = [CONFIG_FILE, LOG_JSON, MANIFEST_FILE]
    return [*names, *map(data_name, rounds), *map(model_name, rounds)]


# --------------------------------------------------------------------------- collection
def collect(
    policy: Policy,
    n: int,
    games: int,
    seed: int,
    record_every: int = 10,
    replan_every: int = 1,
    max_states: int | None = None,
    use_previous: bool = True,
    label_sees: str = "all",
    rules: Rules | None = None,
    lengths: str = "metres",
    keep_bonus: float = 0.0,
    breaching: bool = True,
    wide: bool = False,
    window: float = 2.0,
    candidates: str = "distance",
) -> dict[str, np.ndarray]:
    """States of ``games`` N-vs-N games played by ``policy`` under ``rules``, one kept every
    ``record_every`` steps, each labelled by the expert (``rules``: default ``Rules()``).

    Shapes:
        arrays with a leading state axis ``S``: cand ``(S, N, F, C)``, cmask ``(S, N, F)``,
        cpos ``(S, N, F, 2)``, rot ``(S, N, 2)``, dxyz ``(S, N, 3)``, nbr and nmask
        ``(S, N, F_D)``, label ``(S, N)`` (a slot, ``F`` for hold, ``-1`` ignored), gap
        ``(S, N, F)`` float16 and arc ``(S, N)`` (:class:`StateLabels`), game ``(S,)`` (the
        seed of the state's game), and with ``wide`` the wide view ``(S, N, W)``.
    """
    rules = rules if rules is not None else Rules()
    game = Game(
        sample_scenario(n, seed=seed, games=games, config=rules.scenario),
        replace(rules.game, replan_every=replan_every),
        rules.perception,
    )
    policy.reset(game, np.random.default_rng(seed))
    prev: np.ndarray | None = None
    out: dict[str, list] = {k: [] for k in (WIDE_FIELDS if wide else FIELDS)}

    def record(game: Game, targets: np.ndarray) -> None:
        if int(game.steps.max()) % record_every != 0:
            return
        inputs, obs = coord_inputs(
            game,
            prev if use_previous else None,
            lengths=lengths,
            breaching=breaching,
            wide=wide,
            candidates=candidates,
        )
        labels = label_states(game, obs, label_sees, prev, keep_bonus, window)
        label = labels.label.reshape(games, n)
        live = ~game.done
        f = obs.candidates.shape[-1]
        shp = (games, n)
        if wide:
            assert inputs.wide is not None
            out["wide"].append(inputs.wide.reshape(*shp, -1)[live])
        out["game"].append(seed + np.flatnonzero(live))
        for k, v in (
            ("cand", inputs.cand.reshape(*shp, f, -1)),
            ("cmask", inputs.cmask.reshape(*shp, f)),
            ("cpos", inputs.cpos.reshape(*shp, f, 2)),
            ("rot", inputs.rot.reshape(*shp, 2)),
            ("dxyz", inputs.dxyz.reshape(*shp, 3)),
            ("nbr", obs.neighbours.astype(np.int16)),
            ("nmask", obs.neighbour_mask),
            ("label", label.astype(np.int8)),
            ("gap", np.minimum(labels.gap, GAP_NONE).reshape(*shp, f).astype(np.float16)),
            ("arc", labels.arc.reshape(shp)),
        ):
            out[k].append(v[live])

    def decided(game: Game, targets: np.ndarray) -> None:
        nonlocal prev
        prev = targets

    run(game, policy, replan_every, on_state=record, on_decision=decided)
    data = {k: np.concatenate(v) for k, v in out.items()}
    if max_states is not None and len(data["label"]) > max_states:
        keep = np.random.default_rng(seed).choice(len(data["label"]), max_states, replace=False)
        data = {k: v[np.sort(keep)] for k, v in data.items()}
    return data


def member(key: int | str) -> str:
    """The prefix of a game group's arrays in a round file: ``n10``, or ``c40`` for the
    calibrated games of 40 defenders."""
    return f"n{key}" if isinstance(key, int) else key


def round_bytes(groups: dict) -> bytes:
    """The ``.npz`` file of one round (its bytes depend on the arrays alone)."""
    flat = {f"{member(n)}_{k}": v for n, g in groups.items() for k, v in g.items()}
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **flat)  # type: ignore[arg-type]  # stubs type kwargs as bool
    return buffer.getvalue()


def read_round(
    path: Path, config: DaggerConfig
) -> tuple[dict[int | str, dict[str, np.ndarray]], str]:
    """The states of one round's file and its sha256, checked against ``config``.

    Raises:
        PerimeterDefenseError: the file is missing, damaged or not what ``config`` records.
    """
    raw = read_input_bytes(path, "round data", MAX_ROUND_BYTES)
    names = [f"{member(g.key)}_{k}" for g in config.groups() for k in round_fields(config)]
    arrays = npz_arrays(raw, "round data", path, MAX_ROUND_BYTES, expected=names)
    return check_round(arrays, config, path), hashlib.sha256(raw).hexdigest()


def check_round(
    arrays: dict[str, np.ndarray], config: DaggerConfig, path: Path
) -> dict[int | str, dict[str, np.ndarray]]:
    """The arrays of a round file grouped by team size, after checking every member's
    presence, dtype, shape and range against ``config``.

    Raises:
        PerimeterDefenseError: naming the first member that is missing, extra or wrong.
    """
    where = str(path)
    names = round_fields(config)
    expected = {f"{member(g.key)}_{k}" for g in config.groups() for k in names}
    missing = sorted(expected - set(arrays))
    if missing:
        raise PerimeterDefenseError(f"{where!r} lacks {missing[0]} ({len(missing)} missing)")
    extra = sorted(set(arrays) - expected)
    if extra:
        raise PerimeterDefenseError(f"{where!r} holds {extra[0]!r}, which the recipe never writes")
    f, fd = config.n_candidates, config.rules.perception.n_defender_features
    groups: dict[int | str, dict[str, np.ndarray]] = {}
    for group in config.groups():
        n, tag = group.n, member(group.key)
        g = {k: arrays[f"{tag}_{k}"] for k in names}
        s = g["label"].shape[0] if g["label"].ndim else 0
        if s == 0:
            raise PerimeterDefenseError(f"{where!r} holds no state of group {tag}")
        shapes = {
            "cand": ((s, n, f, candidate_channels(config.breaching_feature)), np.float32),
            "cmask": ((s, n, f), np.bool_),
            "cpos": ((s, n, f, 2), np.float32),
            "rot": ((s, n, 2), np.float32),
            "dxyz": ((s, n, 3), np.float32),
            "nbr": ((s, n, fd), np.int16),
            "nmask": ((s, n, fd), np.bool_),
            "label": ((s, n), np.int8),
            "gap": ((s, n, f), np.float16),
            "arc": ((s, n), np.float32),
            "game": ((s,), np.int64),
        }
        if config.wide_view:
            shapes["wide"] = ((s, n, WIDE_CHANNELS), np.float32)
        for k, (shape, dtype) in shapes.items():
            if g[k].shape != shape or g[k].dtype != dtype:
                raise PerimeterDefenseError(
                    f"{where!r}: {tag}_{k} is {g[k].dtype}{list(g[k].shape)}, "
                    f"expected {np.dtype(dtype)}{list(shape)}"
                )
        for k in ("cand", "cpos", "rot", "dxyz", *(("wide",) if config.wide_view else ())):
            if not np.isfinite(g[k]).all():
                raise PerimeterDefenseError(f"{where!r}: {tag}_{k} holds non-finite values")
        if ((g["label"] < -1) | (g["label"] > f)).any():
            raise PerimeterDefenseError(f"{where!r}: {tag}_label lies outside [-1, {f}]")
        kept = g["nbr"][g["nmask"]]
        if ((kept < 0) | (kept >= n)).any():
            raise PerimeterDefenseError(f"{where!r}: {tag}_nbr names a defender outside [0, {n})")
        groups[group.key] = g
    return groups


def merge(a: dict, b: dict) -> dict:
    out = {n: dict(g) for n, g in a.items()}
    for n, g in b.items():
        if n in out:
            out[n] = {k: np.concatenate([out[n][k], g[k]]) for k in g}
        else:
            out[n] = dict(g)
    return out


# --------------------------------------------------------------------------- files
def _json_bytes(data: Any) -> bytes:
    return (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()


def _model_bytes(model: CoordinationNetwork, **meta: Any) -> bytes:
    # to memory, not to the temporary file: torch names a file's records after the file, so
    # the same network saved under two temporary names would give two different files
    buffer = io.BytesIO()
    save_coord(model, buffer, **meta)  # type: ignore[arg-type]  # torch.save takes a file too
    return buffer.getvalue()


class _TextLog:
    """``log.txt``: lines appended, never through a symbolic link."""

    def __init__(self, path: Path, echo: Callable[[str], None] | None) -> None:
        self.path = path
        self.echo = echo

    def check(self) -> None:
        if self.path.is_symlink() or (self.path.exists() and not self.path.is_file()):
            raise PerimeterDefenseError(
                f"{str(self.path)!r} is a symbolic link or not a regular file; "
                "the run appends to it only as a plain file: remove it"
            )

    def __call__(self, message: str) -> None:
        if self.echo is not None:
            self.echo(message)
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:  # a link put there while the run goes on
            raise PerimeterDefenseError(f"cannot append to {str(self.path)!r}: {exc}") from None
        try:
            os.write(fd, (message + "\n").encode())
        finally:
            os.close(fd)


# --------------------------------------------------------------------------- DAgger
def run_dagger(
    config: DaggerConfig,
    out: str | os.PathLike,
    export: str | os.PathLike | None = None,
    log: Callable[[str], None] | None = print,
    command: str | None = None,
) -> dict:
    """Run (or finish) the DAgger rounds of ``config`` in the folder ``out``.

    Args:
        config: the recipe.
        out: run folder (see the module's docstring for what it holds).
        export: also write the last round's network to this file.
        log: where progress lines go besides ``log.txt`` (None: only there).
        command: the command line that asked for the run, kept in ``manifest.json``.

    Returns:
        ``{"rounds": [...], "model": path of the last network}``; the rows are ``log.json``'s.

    Raises:
        PerimeterDefenseError: the folder is in use by another run, holds a run of another
            recipe, or holds files the run cannot use; nothing is written then.
    """
    network = config.network()  # checked before anything touches the disk
    out = Path(out)
    with run_folder_lock(out, LOCK_FILE):
        return _run(config, network, out, Path(export) if export else None, log, command)


def _check_config_file(out: Path, config: DaggerConfig) -> dict:
    """The recipe record of the folder; refuses a folder holding a run of another recipe."""
    record = {"format": RUN_FORMAT, "dagger_config": config.to_json()}
    path = out / CONFIG_FILE
    if path.exists() or path.is_symlink():
        stored = read_json(path, "run record")
        if not isinstance(stored, dict) or stored.get("format") != RUN_FORMAT:
            raise PerimeterDefenseError(
                f"{str(path)!r} is not a DAgger run record; use another --out folder"
            )
        old = stored.get("dagger_config")
        new = json.loads(json.dumps(record["dagger_config"]))
        if old != new:
            old = old if isinstance(old, dict) else {}
            changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise PerimeterDefenseError(
                f"{str(out)!r} holds a DAgger run with other settings ({', '.join(changed)});"
                " use another --out folder or the same settings to resume"
            )
        return record
    found = sorted(p.name for p in out.glob("*-round*") if p.name.endswith((".npz", ".pt")))
    if found:
        raise PerimeterDefenseError(
            f"{str(out)!r} holds {found[0]} but no {CONFIG_FILE}: not a run of this version;"
            " use another --out folder"
        )
    atomic_write_bytes(path, _json_bytes(record))
    return record


def _trusted_model(path: Path, want: dict) -> tuple[CoordinationNetwork, dict] | str:
    """The network of a finished round, or why it cannot be trusted (it must have been
    trained on exactly ``want``'s recipe and data)."""
    if not path.exists() and not path.is_symlink():
        return "missing"
    try:
        model, meta = load_coord(path)
    except PerimeterDefenseError as exc:
        return str(exc)
    for key, value in want.items():
        if meta.get(key) != value:
            return f"it was trained on other {key.split('_')[0]}"
    if not all(k in meta for k in ("history", "val_acc", "states")):
        return "it lacks its training history"
    return model, meta


def _round_row(meta: dict) -> dict:
    return {
        "round": meta["round"],
        "epochs": len(meta["history"]),
        "states": {str(n): s for n, s in meta["states"].items()},
        "history": [
            {
                k: ({str(n): a for n, a in v.items()} if isinstance(v, dict) else v)
                for k, v in h.items()
            }
            for h in meta["history"]
        ],
        "val_acc": {str(n): a for n, a in meta["val_acc"].items()},
    }


def _run(
    config: DaggerConfig,
    network: CoordConfig,
    out: Path,
    export: Path | None,
    echo: Callable[[str], None] | None,
    command: str | None = None,
) -> dict:
    log = _TextLog(out / LOG_TEXT, echo)
    log.check()
    remove_stale_temporaries(out, run_files(config))
    if export is not None:
        remove_stale_temporaries(export.parent, [export.name])
    record = _check_config_file(out, config)
    config_sha = hashlib.sha256(_json_bytes(record)).hexdigest()
    torch.set_num_threads(1)
    data: dict = {}
    data_sha: list[str] = []
    rows: list[dict] = []
    model: CoordinationNetwork | None = None
    start = time.perf_counter()
    manifest = RunManifest(out / MANIFEST_FILE, config, command)
    for r in range(config.rounds + 1):
        cpu0 = time.process_time()
        path = out / data_name(r)
        t0 = time.perf_counter()
        new: dict[int | str, dict[str, np.ndarray]] | None = None
        if path.exists() or path.is_symlink():
            try:
                new, sha = read_round(path, config)
            except PerimeterDefenseError as exc:
                log(f"round {r}: {exc}; collecting it again")
        if new is None:
            new = _collect_round(config, out, r)
            raw = round_bytes(new)
            atomic_write_bytes(path, raw)
            sha = hashlib.sha256(raw).hexdigest()
        data = merge(data, new)
        data_sha.append(sha)
        log(
            f"round {r}: states "
            + " ".join(f"{group_tag(n)}:{len(g['label'])}" for n, g in by_group(new))
            + f" (aggregate {sum(len(g['label']) for g in data.values())})"
            + f" in {time.perf_counter() - t0:.0f}s"
        )
        model_path = out / model_name(r)
        want = {"round": r, "config_sha256": config_sha, "data_sha256": list(data_sha)}
        found = _trusted_model(model_path, want)
        if isinstance(found, tuple):
            model, meta = found
            log(f"round {r}: network kept from {model_path.name}")
        else:
            if found != "missing":
                log(f"round {r}: {model_path.name} is not used ({found}); training again")
            t0 = time.perf_counter()
            model, info = train_model(
                data,
                network,
                config.round_epochs(r),
                lr=config.lr,
                seed=config.seed + r,
                init=model if config.warm_start else None,
                log=log,
                temperature=config.label_temperature,
                aim_weight=config.aim_weight,
                split_by=config.validation,
                coverage_weight=config.coverage_weight,
                coverage_temperature=config.coverage_temperature,
            )
            meta = {
                **want,
                "states": {n: int(len(g["label"])) for n, g in new.items()},
                "history": info["history"],
                "val_acc": info["history"][-1]["val_acc"] if info["history"] else {},
            }
            atomic_write_bytes(model_path, _model_bytes(model, **meta))
            log(f"round {r}: trained in {time.perf_counter() - t0:.0f}s")
        rows.append(_round_row(meta))
        atomic_write_bytes(out / LOG_JSON, _json_bytes(rows))
        manifest.round_done(r, {n: len(g["label"]) for n, g in new.items()}, cpu0)
    last = out / model_name(config.rounds)
    if export is not None:
        atomic_write_bytes(export, read_input_bytes(last, "checkpoint"))
        log(f"network written to {export}")
    log(f"done in {time.perf_counter() - start:.0f}s")
    return {"rounds": rows, "model": str(last)}


def _collect_round(
    config: DaggerConfig, out: Path, r: int
) -> dict[int | str, dict[str, np.ndarray]]:
    """The states of round ``r``: the expert's games (r = 0) or the previous network's."""
    new = {}
    for group in config.groups():
        seed = config.game_seed(r, group.key)
        if r == 0:
            policy: Policy = ExpertPolicy()
            replan = EXPERT_REPLAN_EVERY
        else:
            policy = CoordinationPolicy(
                out / model_name(r - 1),
                allow_hold=config.rollout_hold,
                threads=None,
                temperature=config.rollout_temperature,
            )
            replan = config.rollout_replan_every
        new[group.key] = collect(
            policy,
            group.n,
            group.games,
            seed,
            group.every,
            replan,
            max_states=config.max_states,
            use_previous=(r > 0 or config.round0_previous),
            label_sees=config.expert_sees,
            rules=group.rules,
            lengths=config.lengths,
            keep_bonus=config.keep_bonus,
            breaching=config.breaching_feature,
            wide=config.wide_view,
            window=config.label_window,
            candidates=config.candidates,
        )
    return new
