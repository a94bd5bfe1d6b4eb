"""Expert demonstrations for imitation learning (paper section 4.5; rules section 6).

A *sample* is one game state; a *demonstration* is one labelled defender of it: its learning
inputs (:mod:`perimeter_defense.learn.features`) and the expert's choice written as a candidate
slot.

A dataset is a folder of shards ``<part>-<index>.npz`` and a ``manifest.json`` holding the
configuration of each part, its seed, counts and the sha256 of every shard (the format and its
checks: :mod:`perimeter_defense.learn.shards`). Shard ``i`` of a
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
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.backends import check_backend, execute
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import (
    atomic_write_bytes,
    exclusive_lock,
    other_run_error,
    remove_stale_temporaries,
    sha256_file,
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
from perimeter_defense.learn.shards import (
    SPLITS,
    drop_part,
    read_manifest,
    shard_name,
    update_manifest,
)
from perimeter_defense.policies.expert import expert_assignment
from perimeter_defense.policies.registry import make_policy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.payoffs import payoff_matrix
from perimeter_defense.sim.perception import observe, perceived
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario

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
        drop_part(folder, config.part)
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
        update_manifest(folder, config.part, part)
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
    update_manifest(folder, config.part, part)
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


#: Largest team of a generated dataset: its payoff matrices take 48 N^2 bytes (1.2 GB at 5000).
MAX_TEAM_SIZE = 5_000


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
