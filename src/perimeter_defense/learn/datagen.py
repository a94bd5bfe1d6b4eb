"""Expert demonstrations for imitation learning (paper section 4.5; rules section 6).

A *sample* is one game state; a *demonstration* is one labelled defender of it: its learning
inputs (:mod:`perimeter_defense.learn.features`) and the expert's choice written as a candidate
slot.

A dataset is a folder of shards ``<part>-<index>.npz`` and a ``manifest.json`` holding the
configuration of each part, its seed, counts and the sha256 of every shard. Shard ``i`` of a
part is a pure function of (configuration, ``i``), so an interrupted run resumes by writing the
shards that are missing and ends with the very files an uninterrupted run writes. Shards are
built on any backend of :mod:`perimeter_defense.backends` (a local process pool or Ray) and
come back as bytes: only the calling process writes, each file atomically, the manifest after
its shard.

Parts (one per team size ``N``; a dataset may mix sizes):
- ``initial-n<N>``: states drawn from the scenario family (the paper's demonstrations);
- ``rollout<r>-n<N>``: states visited by rolling out a policy (DAgger-style aggregation when
  that policy is the learned one), each labelled by the expert. Every round ``r`` is a new part.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.backends import check_backend, execute
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import (
    atomic_write_bytes,
    atomic_write_text,
    exclusive_lock,
    held_outputs,
    npz_arrays,
    other_run_error,
    read_input_bytes,
    read_json,
    remove_stale_temporaries,
    sha256_file,
    shorten,
    waiting_lock,
)
from perimeter_defense.learn.features import (
    DEAD,
    LABELLED,
    NO_TARGET,
    NOT_A_CANDIDATE,
    candidate_payoffs,
    expert_slots,
    intruder_block,
)
from perimeter_defense.policies.expert import expert_assignment
from perimeter_defense.policies.registry import make_policy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.payoffs import payoff_matrix
from perimeter_defense.sim.perception import observe, perceived
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario

MANIFEST = "manifest.json"
FORMAT = "perimeter-defense-demonstrations/1"
SPLITS = ("train", "val", "test")
#: Scenario seeds of a dataset lie above this offset, far from the small seeds used to evaluate.
_SEED_OFFSET = 10**17
_PART_STRIDE = 10**8


@dataclass(frozen=True)
class DatagenConfig:
    """What one part of a demonstration dataset holds."""

    samples: int = 1000
    """Game states to record (each gives one demonstration per alive defender)."""
    team_size: int = 10
    """N defenders against N intruders."""
    seed: int = 0
    """Seed of the dataset; shard i is a pure function of (seed, round, i)."""
    shard_size: int = 2000
    """States per shard file."""
    rules: Rules = Rules()
    """Scenario family, perception (N_A^f, N_D^f, r_c) and speed ratio of the states."""
    rollout_policy: str | None = None
    """Record the states visited by this policy's games instead of initial states."""
    rollout_checkpoint: str | None = None
    """Checkpoint of a learned rollout policy (default: the shipped one)."""
    round: int = 0
    """Aggregation round of a rollout part (each round is a separate part with its own seeds)."""
    record_every: int = 20
    """Rollouts: keep one state every this many steps of each game."""
    replan_every: int = 5
    """Rollouts: the policy re-plans every this many steps (and at every event)."""
    expert_sees: str = "all"
    """Pairs the labelling expert may match: `candidates` (each defender's perceived intruders,
    as the paper's section 3.4 builds its bipartite graph) or `all` (full information)."""

    def __post_init__(self) -> None:
        for name in ("samples", "team_size", "shard_size", "record_every", "replan_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):  # 40.5 states is a typo
                raise PerimeterDefenseError(f"{name} must be an integer; got {value!r}")
            if value < 1:
                raise PerimeterDefenseError(
                    f"{name} must be at least 1; got {getattr(self, name)!r}"
                )
        if self.team_size > MAX_TEAM_SIZE:
            raise PerimeterDefenseError(
                f"team_size must be at most {MAX_TEAM_SIZE} (the expert labels every state with"
                f" a dense N x N matching); got {self.team_size!r}"
            )
        if self.seed < 0 or self.round < 0:
            raise PerimeterDefenseError(
                f"seed and round must be non-negative; got {self.seed}, {self.round}"
            )
        if self.expert_sees not in ("candidates", "all"):
            raise PerimeterDefenseError(
                f"expert_sees must be candidates or all; got {self.expert_sees!r}"
            )
        if self.rollout_policy is None and self.round != 0:
            raise PerimeterDefenseError(
                "round applies to rollout parts only; give a rollout policy"
            )

    @property
    def part(self) -> str:
        kind = "initial" if self.rollout_policy is None else f"rollout{self.round}"
        return f"{kind}-n{self.team_size}"

    @property
    def n_shards(self) -> int:
        return -(-self.samples // self.shard_size)

    def shard_samples(self, index: int) -> int:
        return min(self.shard_size, self.samples - index * self.shard_size)

    @classmethod
    def make(cls, **options: Any) -> DatagenConfig:
        """A part from flat options: this class's fields and rule options
        (``scenario=``, ``n_intruder_features=``, ``speed_ratio=``, ...)."""
        own = {f.name for f in fields(cls)} - {"rules"}
        return cls(
            **{k: v for k, v in options.items() if k in own},
            rules=Rules.from_options(**{k: v for k, v in options.items() if k not in own}),
        )

    def to_json(self) -> dict[str, Any]:
        """The flat form a manifest stores (the rule options a dataset depends on)."""
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "rules"}
        perception = self.rules.perception
        data.update(
            scenario=self.rules.scenario.name,
            n_intruder_features=perception.n_intruder_features,
            n_defender_features=perception.n_defender_features,
            communication_range=perception.communication_range,
            speed_ratio=self.rules.game.speed_ratio,
        )
        # other rules only where they differ from the defaults, so older manifests still match
        default = Rules().options()
        for key, value in self.rules.options().items():
            if key not in data and key != "replan_every" and value != default[key]:
                data[key] = value
        data.update(self.rules.extra_options())
        return data

    def scenario_seed(self, index: int) -> int:
        """Seed of the first game of shard ``index``."""
        part = (
            self.team_size
            if self.rollout_policy is None
            else (1 + self.round) * 10**4 + self.team_size
        )
        return _SEED_OFFSET * (1 + self.seed) + _PART_STRIDE * part + index * self.shard_size * 4


def label_states(
    defenders: np.ndarray,
    intruders: np.ndarray,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    radius: float,
    config: DatagenConfig,
) -> dict[str, np.ndarray]:
    """Perception, learning inputs and expert labels of a batch of states.

    Shapes:
        defenders ``(S, N, 2)``, intruders ``(S, M, 2)``, alive masks ``(S, N)``, ``(S, M)``
        -> arrays keyed ``intruders (S, N, F_A, 4)``, ``candidate_mask (S, N, F_A)``,
        ``neighbours (S, N, F_D, 3)``, ``neighbour_mask (S, N, F_D)``, ``neighbour_index
        (S, N, F_D)``, ``alive (S, N)``, ``label (S, N)``, ``status (S, N)``.
    """
    obs = observe(
        defenders, intruders, radius, defender_alive, intruder_alive, config.rules.perception
    )
    p = payoff_matrix(defenders, intruders, radius, config.rules.game.speed_ratio)
    p = np.where(defender_alive[:, :, None] & intruder_alive[:, None, :], p, np.inf)
    allowed = perceived(obs) if config.expert_sees == "candidates" else np.isfinite(p)
    targets = (
        np.stack([expert_assignment(p[k], allowed[k]) for k in range(p.shape[0])])
        if p.shape[0]
        else np.zeros(defenders.shape[:2], dtype=np.int64)
    )

    label, status = expert_slots(obs, targets, defender_alive)
    return {
        "intruders": intruder_block(obs, candidate_payoffs(obs, p, radius)),
        "candidate_mask": obs.candidate_mask,
        "neighbours": obs.defender_features.astype(np.float32),
        "neighbour_mask": obs.neighbour_mask,
        "neighbour_index": obs.neighbours.astype(np.int16),
        "alive": defender_alive.copy(),
        "label": label,
        "status": status,
    }


def _initial_states(config: DatagenConfig, index: int):
    s = config.shard_samples(index)
    sc = sample_scenario(
        config.team_size,
        seed=config.scenario_seed(index),
        games=s,
        config=config.rules.scenario,
    )
    b, n, m = s, config.team_size, config.team_size
    return (sc.defenders, sc.intruders, np.ones((b, n), bool), np.ones((b, m), bool), sc.radius)


def _rollout_states(config: DatagenConfig, index: int):

    want = config.shard_samples(index)
    options: dict[str, Any] = (
        {"checkpoint": config.rollout_checkpoint} if config.rollout_checkpoint else {}
    )
    assert config.rollout_policy is not None
    policy = make_policy(config.rollout_policy, **options)
    game_config = replace(config.rules.game, replan_every=config.replan_every)
    states: list[tuple] = []
    collected = 0
    seed = config.scenario_seed(index)
    batch = max(1, min(64, want // 10 + 1))
    while collected < want:
        sc = sample_scenario(config.team_size, seed=seed, games=batch, config=config.rules.scenario)
        game = Game(sc, game_config, config.rules.perception)
        policy.reset(game, np.random.default_rng(seed))

        def record(game: Game, targets: np.ndarray) -> None:
            nonlocal collected
            if int(game.steps.max()) % config.record_every == 0:
                keep = ~game.done & game.defender_alive.any(axis=1)
                k = np.flatnonzero(keep)[: want - collected]
                if k.size:
                    states.append(
                        (
                            game.defenders[k].copy(),
                            game.intruders[k].copy(),
                            game.defender_alive[k].copy(),
                            game.intruder_alive[k].copy(),
                        )
                    )
                    collected += k.size

        run(
            game,
            policy,
            config.replan_every,
            on_state=record,
            until=lambda game: collected >= want,
        )
        seed += batch
    d, a, da, aa = (np.concatenate([s[i] for s in states]) for i in range(4))
    return d, a, da, aa, float(sc.radius)


def make_shard(config: DatagenConfig, index: int) -> dict[str, np.ndarray]:
    """The arrays of shard ``index``: a pure function of ``(config, index)``.

    Besides the :func:`label_states` arrays it holds the states themselves (``defenders``,
    ``intruders``, ``intruder_alive``, ``radius``) and ``split (S,)``: 0 train, 1 val, 2 test,
    exactly 60/20/20 within the shard up to rounding.
    """
    if config.rollout_policy is None:
        d, a, da, aa, radius = _initial_states(config, index)
    else:
        d, a, da, aa, radius = _rollout_states(config, index)
    out = label_states(d, a, da, aa, radius, config)
    s = d.shape[0]
    rng = np.random.default_rng([config.seed, config.round, index, 7])
    split = np.zeros(s, dtype=np.int8)
    order = rng.permutation(s)
    split[order[int(round(0.6 * s)) : int(round(0.8 * s))]] = 1
    split[order[int(round(0.8 * s)) :]] = 2
    out.update(
        defenders=d.astype(np.float32),
        intruders_state=a.astype(np.float32),
        intruder_alive=aa,
        radius=np.array(radius, dtype=np.float64),
        split=split,
    )
    return out


def _counts(status: np.ndarray, split: np.ndarray) -> dict[str, int]:
    return {
        "samples": int(status.shape[0]),
        "defenders": int((status != DEAD).sum()),
        "labelled": int((status == LABELLED).sum()),
        "no_target": int((status == NO_TARGET).sum()),
        "not_a_candidate": int((status == NOT_A_CANDIDATE).sum()),
        **{f"{name}_samples": int((split == k).sum()) for k, name in enumerate(SPLITS)},
    }


def shard_bytes(job: tuple[DatagenConfig, int]) -> tuple[int, bytes, dict[str, int]]:
    """``(index, contents of the .npz file, counts)`` of shard ``index``; runs on any backend.

    The bytes depend on ``(config, index)`` alone (``numpy.savez`` stamps no time on its
    members), so a shard built by Ray equals one built by the local pool.
    """
    config, index = job
    if config.rollout_policy is not None:
        import torch

        torch.set_num_threads(1)  # one process per core already
    arrays = make_shard(config, index)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # type: ignore[arg-type]  # stubs type the kwargs as bool
    return index, buffer.getvalue(), _counts(arrays["status"], arrays["split"])


def shard_name(part: str, index: int) -> str:
    return f"{part}-{index:05d}.npz"


def read_manifest(folder: str | os.PathLike) -> dict:
    """The manifest of a dataset folder (an empty one if there is none yet).

    Raises:
        PerimeterDefenseError: the manifest is not one this package writes, or a shard entry
            names anything but a plain file name inside the folder (no ``..``, no path).
    """
    path = Path(folder) / MANIFEST
    if not path.exists():
        return {"format": FORMAT, "parts": {}}
    data = read_json(path, "manifest")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise PerimeterDefenseError(f"{str(path)!r} is not a demonstration manifest ({FORMAT})")
    parts = data.get("parts")
    if not isinstance(parts, dict):
        raise PerimeterDefenseError(f"{str(path)!r}: 'parts' must be an object of dataset parts")
    for name, part in parts.items():
        if (
            not isinstance(part, dict)
            or not isinstance(part.get("config"), dict)
            or not isinstance(part.get("shards"), dict)
            or not all(
                isinstance(e, dict) and isinstance(e.get("file"), str) and "sha256" in e
                for e in part["shards"].values()
            )
        ):
            raise PerimeterDefenseError(
                f"{str(path)!r}: part {name!r} must hold a config and an object of shards"
            )
        if not isinstance(part.get("complete", True), bool):
            raise PerimeterDefenseError(
                f"{str(path)!r}: 'complete' of part {name!r} must be a bool"
            )
        for count in ("samples", "shard_size"):  # they give the shards a complete part lists
            value = part["config"].get(count)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PerimeterDefenseError(
                    f"{str(path)!r}: part {name!r} has {count} = {shorten(repr(value))} in its"
                    " config; expected a positive integer"
                )
        for entry in part["shards"].values():
            file = entry["file"]
            if not file.endswith(".npz") or "/" in file or "\\" in file or "\0" in file:
                raise PerimeterDefenseError(
                    f"{str(path)!r}: part {name!r} names the shard {file[:80]!r}; a shard is a"
                    " plain file name inside the dataset folder"
                )
    return data


#: Every array a shard holds: those training reads, and the raw states (kept so a shard can
#: be re-labelled or drawn). Any other member of a shard file is refused unread.
SHARD_MEMBERS = (
    "intruders",
    "candidate_mask",
    "neighbours",
    "neighbour_mask",
    "neighbour_index",
    "alive",
    "label",
    "status",
    "defenders",
    "intruders_state",
    "intruder_alive",
    "radius",
    "split",
)

#: Shard arrays training reads: name -> (dtype kind, shape in terms of S, N, F_A, F_D).
_SHARD_ARRAYS = {
    "intruders": ("f", ("S", "N", "F_A", 4)),
    "candidate_mask": ("b", ("S", "N", "F_A")),
    "neighbours": ("f", ("S", "N", "F_D", 3)),
    "neighbour_mask": ("b", ("S", "N", "F_D")),
    "neighbour_index": ("i", ("S", "N", "F_D")),
    "alive": ("b", ("S", "N")),
    "label": ("i", ("S", "N")),
    "split": ("i", ("S",)),
}


def check_shard(arrays: dict[str, np.ndarray], config: dict, where: str) -> None:
    """Raise unless a shard's arrays are what its part's ``config`` (a manifest entry) says:
    every array present with its shape for the part's team size and perception, finite
    features, labels among the candidate slots, neighbours among the team, known splits.

    Raises:
        PerimeterDefenseError: naming the shard and the first array that is wrong.
    """
    sizes: dict[str, int] = {}
    for key, name in (
        ("N", "team_size"),
        ("F_A", "n_intruder_features"),
        ("F_D", "n_defender_features"),
    ):
        value = config.get(name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise PerimeterDefenseError(f"the part of {where} has no valid {name} in its config")
        sizes[key] = value
    if "label" not in arrays or arrays["label"].ndim < 1:
        raise PerimeterDefenseError(f"{where} lacks the array 'label'")
    sizes["S"] = int(arrays["label"].shape[0])
    for name, (kind, dims) in _SHARD_ARRAYS.items():
        if name not in arrays:
            raise PerimeterDefenseError(f"{where} lacks the array {name!r}")
        a = arrays[name]
        shape = tuple(sizes[d] if isinstance(d, str) else d for d in dims)
        if a.shape != shape or a.dtype.kind != kind:
            raise PerimeterDefenseError(
                f"{where}: {name} is {a.dtype}{list(a.shape)}, expected {list(shape)} of kind"
                f" {kind!r} for team size {sizes['N']}, N_A^f {sizes['F_A']}, N_D^f {sizes['F_D']}"
            )
    for name in ("intruders", "neighbours"):
        if not np.isfinite(arrays[name]).all():
            raise PerimeterDefenseError(f"{where}: {name} holds NaN or infinite values")
    label = arrays["label"]
    if ((label < -1) | (label >= sizes["F_A"])).any():
        raise PerimeterDefenseError(
            f"{where}: label holds values outside [-1, {sizes['F_A'] - 1}] (candidate slots)"
        )
    index, mask = arrays["neighbour_index"], arrays["neighbour_mask"]
    if ((index[mask] < 0) | (index[mask] >= sizes["N"])).any():
        raise PerimeterDefenseError(f"{where}: neighbour_index names defenders outside the team")
    if not np.isin(arrays["split"], (0, 1, 2)).all():
        raise PerimeterDefenseError(f"{where}: split holds values other than 0, 1, 2")


def _totals(part: dict) -> dict[str, int]:
    total: dict[str, int] = {}
    for shard in part["shards"].values():
        for key, value in shard["counts"].items():
            total[key] = total.get(key, 0) + value
    return total


def generate(
    config: DatagenConfig,
    folder: str | os.PathLike,
    workers: int = 1,
    progress: bool = False,
    max_new_shards: int | None = None,
    backend: str = "local",
    address: str | None = None,
    overwrite: bool = False,
) -> dict:
    """Write (or complete) one part of a dataset; returns the part's manifest entry.

    Args:
        config: what to record.
        folder: dataset folder; other parts already in it are kept.
        workers: processes of the local pool (1: in this process) or CPUs of a local Ray.
        progress: show a progress bar.
        max_new_shards: stop after writing this many shards (the rest are written by a later
            call with the same configuration, as after an interruption).
        backend: ``local`` or ``ray`` (see :func:`perimeter_defense.backends.execute`).
        address: Ray cluster to join (``ray`` only; default a local Ray).
        overwrite: replace the part when the folder holds it made with other settings.

    Raises:
        PerimeterDefenseError: the folder already holds this part with another configuration
            (without ``overwrite``), or the backend options are wrong (Ray missing,
            ``address`` without ``ray``).
    """
    check_backend(backend, workers, address)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # one writer per part; several parts may be written into one folder at once, and each
    # manifest update merges this part into what is on disk under a short lock
    with exclusive_lock(
        folder / f".{config.part}.lock", f"part {config.part!r} of {str(folder)!r}"
    ):
        return _generate_part(
            config, folder, workers, progress, max_new_shards, backend, address, overwrite
        )


def _update_manifest(folder: Path, name: str, part: dict) -> None:
    with waiting_lock(folder / ".manifest.lock"):
        remove_stale_temporaries(folder, [MANIFEST])
        manifest = read_manifest(folder)
        manifest["parts"][name] = part
        atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=1) + "\n")


def _drop_part(folder: Path, name: str) -> None:
    """Remove part ``name`` of a dataset: its manifest entry, then its shards (an entry always
    names a complete file)."""
    with waiting_lock(folder / ".manifest.lock"):
        remove_stale_temporaries(folder, [MANIFEST])
        manifest = read_manifest(folder)
        manifest["parts"].pop(name, None)
        atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    for shard in held_outputs(folder, [f"{name}-[0-9]*.npz"]):
        (folder / shard).unlink()


def _generate_part(
    config: DatagenConfig,
    folder: Path,
    workers: int,
    progress: bool,
    max_new_shards: int | None,
    backend: str,
    address: str | None,
    overwrite: bool,
) -> dict:
    remove_stale_temporaries(folder, [shard_name(config.part, i) for i in range(config.n_shards)])
    with waiting_lock(folder / ".manifest.lock"):
        manifest = read_manifest(folder)
    wanted = config.to_json()
    part = manifest["parts"].get(config.part)
    if part is not None and part["config"] != wanted:
        if not overwrite:
            changed = sorted(k for k in wanted if part["config"].get(k) != wanted[k])
            raise other_run_error(
                folder, f"part {config.part!r}", f"made with other settings ({', '.join(changed)})"
            )
        _drop_part(folder, config.part)
        part = None
    if part is None:
        part = {"config": wanted, "shards": {}}
    todo = []
    for i in range(config.n_shards):
        entry = part["shards"].get(str(i))
        path = folder / shard_name(config.part, i)
        if entry is not None and path.exists() and sha256_file(path) == entry["sha256"]:
            continue
        part["shards"].pop(str(i), None)
        todo.append(i)
    if max_new_shards is not None:
        todo = todo[:max_new_shards]
    bar = None
    if progress:
        from tqdm import tqdm

        done = sum(config.shard_samples(int(i)) for i in part["shards"])
        bar = tqdm(total=config.samples, initial=done, unit="state", desc=f"generate {config.part}")

    def record(_: int, result: tuple[int, bytes, dict[str, int]]) -> None:
        index, data, counts = result
        # the shard before its manifest entry: an entry always names a complete file
        atomic_write_bytes(folder / shard_name(config.part, index), data)
        part["shards"][str(index)] = {
            "file": shard_name(config.part, index),
            "sha256": hashlib.sha256(data).hexdigest(),
            "counts": counts,
        }
        part["shards"] = dict(sorted(part["shards"].items(), key=lambda kv: int(kv[0])))
        part["totals"] = _totals(part)
        part["complete"] = len(part["shards"]) == config.n_shards
        _update_manifest(folder, config.part, part)
        if bar is not None:
            bar.update(counts["samples"])

    try:
        execute(
            shard_bytes,
            [(config, i) for i in todo],
            record,
            backend=backend,
            workers=workers,
            address=address,
        )
    finally:
        if bar is not None:
            bar.close()
    part["totals"] = _totals(part)
    part["complete"] = len(part["shards"]) == config.n_shards
    _update_manifest(folder, config.part, part)
    return part


def summary_lines(part: dict) -> list[str]:
    """Human-readable counts of a part, with the share of defenders left unlabelled."""
    t = part.get("totals", {})
    defenders = max(t.get("defenders", 0), 1)
    return [
        f"part {part['config']['rollout_policy'] and 'rollout' or 'initial'}: "
        f"{t.get('samples', 0)} states, {t.get('labelled', 0)} demonstrations "
        f"(train/val/test states {t.get('train_samples', 0)}/{t.get('val_samples', 0)}/"
        f"{t.get('test_samples', 0)})",
        f"  defenders with no expert target: {t.get('no_target', 0) / defenders:.2%}; "
        f"expert target not among the candidates: {t.get('not_a_candidate', 0) / defenders:.2%} "
        f"(both masked out of the loss)",
    ]


def check_folder(folder: str | os.PathLike) -> Path:
    """``folder`` as a path, once it is known to be a dataset folder with a manifest.

    Raises:
        PerimeterDefenseError: it does not exist, is not a folder, or holds no manifest.
    """
    folder = Path(folder)
    if not folder.exists():
        raise PerimeterDefenseError(f"dataset folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise PerimeterDefenseError(f"dataset {str(folder)!r} is not a folder")
    if not (folder / MANIFEST).exists():
        raise PerimeterDefenseError(f"{str(folder)!r} holds no {MANIFEST}; run generate first")
    return folder


def incomplete_parts(manifest: dict) -> list[str]:
    """Parts of a manifest whose generation has not finished: ``"complete": false``, or fewer
    (or more) shards listed than its ``samples`` and ``shard_size`` make."""
    return [
        name
        for name, part in manifest["parts"].items()
        if part.get("complete") is False
        or _expected_shards(part) not in (None, len(part["shards"]))
    ]


def _expected_shards(part: dict) -> int | None:
    config = part["config"]
    samples, size = config.get("samples"), config.get("shard_size")
    if not (isinstance(samples, int) and isinstance(size, int)) or size < 1:
        return None
    return -(-samples // size)


def check_complete(folder: str | os.PathLike, manifest: dict) -> None:
    """Refuse a dataset with a part that ``generate`` has not finished writing."""
    todo = incomplete_parts(manifest)
    if todo:
        part = manifest["parts"][todo[0]]
        expected = _expected_shards(part)
        want = "?" if expected is None else str(expected)
        raise PerimeterDefenseError(
            f"part {todo[0]!r} of {str(folder)!r} is incomplete ({len(part['shards'])} of {want}"
            " shards); rerun its generate command to finish it, or pass --allow-incomplete"
        )


#: Largest shard file read, and most bytes its arrays may take decompressed (the default 2000
#: states of N = 10 are about 5 MB): the archive limit of every ``.npz`` the package reads.
MAX_SHARD_BYTES = 256 << 20
#: Largest team of a generated dataset: its payoff matrices take 48 N^2 bytes (1.2 GB at 5000).
MAX_TEAM_SIZE = 5_000


def _shard_path(folder: Path, file: str, part: str) -> Path:
    """The shard ``file`` of ``folder``, refused when it is a link that leads out of it."""
    path = folder / file
    if path.is_symlink():
        target = path.resolve()
        if not target.is_relative_to(folder.resolve()):
            raise PerimeterDefenseError(
                f"shard {str(path)!r} of part {part!r} links outside the dataset folder"
            )
    return path


def load_split(
    folder: str | os.PathLike, split: str, verify: bool = True, allow_incomplete: bool = False
) -> list[dict]:
    """The arrays of every shard of a dataset, restricted to one split.

    Every shard is read only when it is a regular file inside the folder, within
    :data:`MAX_SHARD_BYTES`, with its manifest checksum (``verify``), and checked by
    :func:`check_shard` against its part's configuration.

    Args:
        allow_incomplete: also read parts that ``generate`` has not finished.

    Raises:
        PerimeterDefenseError: missing folder, manifest or shard, a checksum mismatch, an
            unfinished part, or a shard whose arrays disagree with its part.
    """
    if split not in SPLITS:
        raise PerimeterDefenseError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    folder = check_folder(folder)
    manifest = read_manifest(folder)
    if not allow_incomplete:
        check_complete(folder, manifest)
    code = SPLITS.index(split)
    out = []
    seen: set[str] = set()
    for name, part in manifest["parts"].items():
        for entry in part["shards"].values():
            if entry["file"] in seen:  # one shard under two entries would count twice
                raise PerimeterDefenseError(
                    f"the manifest of {str(folder)!r} lists the shard {entry['file']!r} twice"
                )
            seen.add(entry["file"])
            path = _shard_path(folder, entry["file"], name)
            if not path.exists():
                raise PerimeterDefenseError(f"shard {str(path)!r} of part {name!r} is missing")
            raw = read_input_bytes(path, "shard", MAX_SHARD_BYTES)
            if verify and hashlib.sha256(raw).hexdigest() != entry["sha256"]:
                raise PerimeterDefenseError(f"shard {str(path)!r} does not match its checksum")
            arrays = npz_arrays(raw, "shard", path, MAX_SHARD_BYTES, expected=SHARD_MEMBERS)
            check_shard(arrays, part["config"], f"shard {str(path)!r} of part {name!r}")
            keep = arrays["split"] == code
            out.append(
                {
                    k: (v[keep] if v.ndim and v.shape[0] == keep.shape[0] else v)
                    for k, v in arrays.items()
                }
            )
    return out


def throughput(
    samples: int = 4000, team_size: int = 10, workers: int = 1, seed: int = 0
) -> dict[str, float]:
    """Demonstrations per second of :func:`generate` (initial states), for the benchmark.

    Writes into a temporary folder that is removed afterwards.
    """
    import tempfile
    import time

    config = DatagenConfig(
        samples=samples,
        team_size=team_size,
        seed=seed,
        shard_size=max(1, -(-samples // max(workers, 1))),
    )
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        part = generate(config, folder, workers=workers)
        seconds = time.perf_counter() - t0
    demos = part["totals"]["labelled"]
    return {
        "states": float(samples),
        "demonstrations": float(demos),
        "seconds": seconds,
        "demonstrations_per_s": demos / seconds,
        "states_per_s": samples / seconds,
    }
