"""Sweeps of seeded games: every policy on the same scenarios, run locally or on Ray, resumable.

A sweep is a list of :class:`Cell` objects, one game each: a policy, a team size, a trial seed
and the scenario, rule and perception options. :func:`run_cell` is a pure function of its cell,
so a cell gives the same row wherever it runs (a local process pool or a Ray cluster: the
backends of :mod:`perimeter_defense.backends`), and a finished cell never needs to run again:
:func:`evaluate` appends every row to a results log as soon as it arrives (one JSON line,
flushed and fsynced) and skips logged cells on a rerun.

Trial ``t`` at team size ``N`` plays ``sample_scenario(N, seed=seed + t)`` under every policy,
so comparisons between policies are paired (rules section 4).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from perimeter_defense.backends import check_backend, execute
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments.results import (
    CONFIG_JSON,
    RESULTS_CSV,
    RESULTS_JSON,
    RESULTS_LOG,
    ResultRow,
    ResultsLog,
    write_rows,
)
from perimeter_defense.io import (
    atomic_write_text,
    check_run_folder,
    exclusive_lock,
    remove_stale_temporaries,
    sha256_file,
)
from perimeter_defense.learn.paths import default_checkpoint
from perimeter_defense.policies.registry import (
    is_known,
    make_policy,
    policy_names,
    policy_spec,
    split_spec,
)
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario

#: Team sizes of the paper's sweep (paper Table 1-2).
PAPER_SIZES = (2, 4, 6, 8, 10, 20, 40, 60, 80, 100)
#: Policies of the paper's sweep.
PAPER_POLICIES = ("expert", "gnn", "gnn-paper", "greedy", "random", "mlp", "mlp-paper")

#: The lock of an output folder while a sweep writes into it.
EVALUATE_LOCK = ".evaluate.lock"


@dataclass(frozen=True)
class Cell:
    """One seeded game of a sweep; everything :func:`run_cell` needs, and nothing else."""

    policy: str
    """Registered policy name."""
    team_size: int
    """N defenders."""
    seed: int
    """Seed of the scenario and of the policy's own randomness."""
    trial: int = 0
    """Index of the trial within its (policy, size) group."""
    n_intruders: int | None = None
    """M intruders; default N."""
    radius: float | None = None
    """Dome radius; default sqrt(N / N_def)."""
    checkpoint: str | None = None
    """Checkpoint of a learned policy; default the shipped one."""
    rules: Rules = Rules()
    """Game rules, perception and scenario family."""

    @classmethod
    def make(
        cls,
        policy: str,
        team_size: int,
        seed: int,
        trial: int = 0,
        n_intruders: int | None = None,
        radius: float | None = None,
        checkpoint: str | None = None,
        **rule_options: Any,
    ) -> Cell:
        """A cell from flat rule options (``dt=``, ``capture_radius=``, ``scenario=``, ...)."""
        return cls(
            policy,
            team_size,
            seed,
            trial,
            n_intruders,
            radius,
            checkpoint,
            Rules.from_options(**rule_options),
        )

    @property
    def key(self) -> str:
        """Stable identity of the cell: its fields as canonical JSON.

        A learned policy's key also holds the SHA-256 of the checkpoint it plays, so a logged
        game is not reused once the file behind ``checkpoint`` (or the shipped default) changes.
        """
        data = {
            "policy": self.policy,
            "team_size": self.team_size,
            "seed": self.seed,
            "trial": self.trial,
            "n_intruders": self.n_intruders,
            "radius": self.radius,
            "checkpoint": self.checkpoint,
            **self.rules.options(),
            **self.rules.extra_options(),
        }
        model = _checkpoint_fingerprint(self.policy, self.checkpoint)
        if model is not None:
            data["model_sha256"] = model
        return json.dumps(data, sort_keys=True)

    @property
    def cost(self) -> float:
        """Rough relative run time, to schedule big cells first: agents x pairs x game length."""
        n = max(self.team_size, 1)
        m = self.n_intruders if self.n_intruders is not None else n
        length = self.radius if self.radius is not None else math.sqrt(n / 10)
        spec = policy_spec(self.policy)
        weight = 2.0 if spec.learned or spec.information == "state" else 1.0
        return weight * (n + m + n * m / 10) * length / self.rules.game.replan_every**0.5


@dataclass(frozen=True)
class EvaluationConfig:
    """A sweep: policies x team sizes x trials, under one scenario family and set of rules."""

    policies: tuple[str, ...] = PAPER_POLICIES
    """Policies to play, by registered name."""
    sizes: tuple[int, ...] = PAPER_SIZES
    """Team sizes N (N defenders against N intruders)."""
    trials: int = 10
    """Seeded games per (policy, size)."""
    seed: int = 0
    """Trial t uses seed + t."""
    replan_every: int | None = None
    """Re-planning interval of every policy; default each policy's own (the registry's)."""
    radius: float | None = None
    """Dome radius for every size; default sqrt(N / N_def)."""
    checkpoints: dict[str, str] = field(default_factory=dict)
    """Checkpoint per learned policy name; default the shipped ones."""
    rules: Rules = Rules()
    """Game rules, perception and scenario family of every game (its ``replan_every`` is
    replaced by :meth:`replan_for`)."""

    @classmethod
    def make(cls, **options: Any) -> EvaluationConfig:
        """A sweep from flat options: this class's fields and the rule options of
        :meth:`~perimeter_defense.sim.rules.Rules.from_options`."""
        own = {f.name for f in fields(cls)} - {"rules"}
        return cls(
            **{k: v for k, v in options.items() if k in own},
            rules=Rules.from_options(**{k: v for k, v in options.items() if k not in own}),
        )

    def __post_init__(self) -> None:
        object.__setattr__(self, "policies", tuple(self.policies))
        object.__setattr__(self, "sizes", tuple(self.sizes))
        if not self.policies:
            raise PerimeterDefenseError("no policies given")
        if len(set(self.policies)) != len(self.policies):
            raise PerimeterDefenseError(f"policies repeat: {', '.join(self.policies)}")
        if not self.sizes:
            raise PerimeterDefenseError("no team sizes given")
        for n in self.sizes:
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise PerimeterDefenseError(f"team sizes must be integers >= 1; got {n!r}")
        if len(set(self.sizes)) != len(self.sizes):
            raise PerimeterDefenseError(f"team sizes repeat: {', '.join(map(str, self.sizes))}")
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise PerimeterDefenseError(f"trials must be an integer >= 1; got {self.trials!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise PerimeterDefenseError(f"seed must be a non-negative integer; got {self.seed!r}")
        if self.replan_every is not None and (
            not isinstance(self.replan_every, int) or self.replan_every < 1
        ):
            raise PerimeterDefenseError(
                f"replan_every must be an integer >= 1; got {self.replan_every!r}"
            )
        unknown = (
            set(self.checkpoints) - set(self.policies) - {split_spec(p)[0] for p in self.policies}
        )
        if unknown:
            raise PerimeterDefenseError(
                f"checkpoint given for {sorted(unknown)}, which the sweep does not play"
            )

    def replan_for(self, policy: str) -> int:
        """Re-planning interval of ``policy`` in this sweep."""
        if self.replan_every is not None:
            return self.replan_every
        return policy_spec(policy).replan_every

    def to_json(self) -> dict[str, Any]:
        """The configuration as a JSON-ready dict, defaults resolved."""
        options = self.rules.options()
        return {
            "policies": list(self.policies),
            "sizes": list(self.sizes),
            "trials": self.trials,
            "seed": self.seed,
            "scenario": options["scenario"],
            "intruder_strategy": options["intruder_strategy"],
            "replan_every": {p: self.replan_for(p) for p in self.policies},
            "radius": self.radius,
            "n_intruder_features": options["n_intruder_features"],
            "checkpoints": dict(self.checkpoints),
            "dt": options["dt"],
            "capture_radius": options["capture_radius"],
            "speed_ratio": options["speed_ratio"],
            "t_max": options["t_max"],
            **self.rules.extra_options(),
        }


def _checkpoint_fingerprint(policy: str, checkpoint: str | None) -> str | None:
    """SHA-256 of the checkpoint a learned policy plays; ``None`` for other policies or a
    missing file (which :func:`check_policies` reports before any game)."""
    policy = split_spec(policy)[0]
    if not policy_spec(policy).learned:
        return None
    path = Path(checkpoint) if checkpoint else default_checkpoint(policy)
    try:
        stat = path.stat()
    except OSError:
        return None
    return _file_sha256(str(path.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=64)
def _file_sha256(path: str, mtime_ns: int, size: int) -> str:
    """Hash of a file, cached per (path, modification time, size): keys are asked for often."""
    return sha256_file(path)


def make_cells(config: EvaluationConfig) -> list[Cell]:
    """Every cell of a sweep, in table order (policy, size, trial)."""
    return [
        Cell(
            policy=policy,
            team_size=n,
            seed=config.seed + t,
            trial=t,
            radius=config.radius,
            checkpoint=config.checkpoints.get(
                policy, config.checkpoints.get(split_spec(policy)[0])
            ),
            rules=replace(
                config.rules,
                game=replace(config.rules.game, replan_every=config.replan_for(policy)),
            ),
        )
        for policy in config.policies
        for n in config.sizes
        for t in range(config.trials)
    ]


def _policy_options(cell: Cell) -> dict[str, Any]:
    return {"checkpoint": cell.checkpoint} if cell.checkpoint is not None else {}


def play_cell(cell: Cell, record: bool = False, record_every: int = 5):
    """Play the game of ``cell``; returns the :class:`~perimeter_defense.sim.outcome.GameResult`."""

    rules = cell.rules
    scenario = sample_scenario(
        cell.team_size, cell.n_intruders, seed=cell.seed, config=rules.scenario, radius=cell.radius
    )
    policy = make_policy(cell.policy, **_policy_options(cell))
    with _one_torch_thread():
        return play(
            scenario,
            policy,
            rules.game,
            rules.perception,
            seed=cell.seed,
            record=record,
            record_every=record_every,
        )


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Run the learned networks on one thread, restoring the setting afterwards.

    Their layers are tiny (N x 128): on two shared cores a second thread only adds contention
    (measured: a 100-vs-100 gnn game 7x slower with two threads on a loaded machine).
    """
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def run_cell(cell: Cell) -> dict[str, Any]:
    """Play one cell and return its result row (a pure function of the cell but ``wall_clock``)."""
    start = time.perf_counter()
    result = play_cell(cell)
    wall = time.perf_counter() - start
    options = cell.rules.options()
    row = ResultRow(
        policy=cell.policy,
        team_size=cell.team_size,
        n_intruders=int(result.outcome.shape[1]),
        trial=cell.trial,
        seed=cell.seed,
        captures=int(result.captures[0]),
        intrusions=int(result.intrusions[0]),
        unresolved=int(result.unresolved[0]),
        time=round(float(result.time[0]), 9),  # dt steps summed: drop the float noise
        steps=int(result.steps[0]),
        wall_clock=wall,
        radius=float(result.radius),
        scenario=options["scenario"],
        intruder_strategy=options["intruder_strategy"],
        replan_every=options["replan_every"],
        n_intruder_features=options["n_intruder_features"],
        checkpoint=cell.checkpoint,
        dt=options["dt"],
        capture_radius=options["capture_radius"],
        speed_ratio=options["speed_ratio"],
        t_max=options["t_max"],
    ).to_dict()
    return row


def warm_up() -> None:
    """Compile (or load) the game's numba kernels in this process with two tiny games."""
    for policy in ("expert", "greedy"):
        play_cell(Cell.make(policy, 3, 0, t_max=0.05))


# ----------------------------------------------------------------------------------------
# validation


def check_policies(names: Iterable[str], checkpoints: dict[str, str] | None = None) -> None:
    """Raise, naming the policy, unless every name is registered and can be built."""

    known = policy_names()
    checkpoints = checkpoints or {}
    for name in names:
        if not is_known(name):
            raise PerimeterDefenseError(
                f"policy {name!r} is not available; choose from {', '.join(known)}"
                " (any decentralised one may end in +negotiate)"
            )
        path = checkpoints.get(name, checkpoints.get(split_spec(name)[0]))
        options: dict[str, Any] = {"checkpoint": path} if path is not None else {}
        try:
            make_policy(name, **options)
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            raise PerimeterDefenseError(f"policy {name!r} cannot be built: {exc}") from None


def check_config(config: EvaluationConfig) -> None:
    """Validate everything a sweep will use before any game is played."""
    check_policies(config.policies, config.checkpoints)


# ----------------------------------------------------------------------------------------
# sweeps


@dataclass
class EvaluationResult:
    """Rows of a finished sweep, in table order, and where they were written."""

    rows: list[dict[str, Any]]
    computed: int
    """Cells played by this call (the rest came from the results log)."""
    wall_clock: float
    """Seconds this call took."""
    out: Path | None = None


def evaluate(
    config: EvaluationConfig | Sequence[EvaluationConfig],
    out: str | os.PathLike | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> EvaluationResult:
    """Run a sweep, resuming from ``out/results.jsonl``, and write its tables of rows.

    Writes ``results.csv``, ``results.json`` (one row per game, table order) and
    ``config.json`` (the resolved configuration) into ``out``, each atomically. Several
    configurations (a radius sweep, say) run as one pool of cells, rows in the order given.
    A folder holding another sweep's results is refused before any game (see
    :func:`check_sweep_folder`), unless ``overwrite`` replaces that sweep, its log included.
    """
    start = time.perf_counter()
    configs = [config] if isinstance(config, EvaluationConfig) else list(config)
    if not configs:
        raise PerimeterDefenseError("no sweep configuration given")
    for c in configs:
        check_config(c)
    check_backend(backend, workers, address)
    cells = [cell for c in configs for cell in make_cells(c)]
    out_path = Path(out) if out is not None else None
    with contextlib.ExitStack() as stack:
        if out_path is not None:
            # two sweeps into one folder would play every game twice and log it twice
            stack.enter_context(exclusive_lock(out_path / EVALUATE_LOCK, str(out_path)))
            check_sweep_folder(configs, out_path, overwrite)
            remove_stale_temporaries(out_path, (CONFIG_JSON, RESULTS_CSV, RESULTS_JSON))
            write_config(configs, out_path, backend=backend, workers=workers, address=address)
        rows, computed = run_cells(
            cells,
            out_path / RESULTS_LOG if out_path else None,
            backend=backend,
            workers=workers,
            address=address,
            progress=progress,
        )
        if out_path is not None:
            write_rows(rows, out_path)
    return EvaluationResult(rows, computed, time.perf_counter() - start, out_path)


def run_cells(
    cells: Sequence[Cell],
    log_path: str | os.PathLike | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], int]:
    """Play every cell not yet in the results log, biggest first; rows in the order of ``cells``.

    Returns the rows and how many cells were played by this call.
    """
    log = ResultsLog(log_path) if log_path is not None else None
    rows: dict[str, dict[str, Any]] = {}
    # keys once, up front: a checkpoint replaced during the sweep must not change them
    key = {cell: cell.key for cell in cells}
    todo: list[Cell] = []
    queued: set[str] = set()
    for cell in cells:
        if log is not None and key[cell] in log:
            rows[key[cell]] = log.rows[key[cell]]
        elif key[cell] not in queued:
            queued.add(key[cell])
            todo.append(cell)
    todo.sort(key=lambda c: -c.cost)  # big cells first, so no worker idles at the end

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(rows) + len(todo),
            initial=len(rows),
            unit="game",
            desc="evaluate",
            dynamic_ncols=True,
        )

    def finished(k: int, row: dict[str, Any]) -> None:
        cell = todo[k]
        if log is not None:
            log.append(key[cell], row)
        rows[key[cell]] = row
        if bar is not None:
            bar.set_postfix_str(f"{cell.policy} N={cell.team_size}", refresh=False)
            bar.update(1)

    if todo and backend == "local":
        warm_up()  # compile the kernels once here, not once per forked worker
    try:
        execute(run_cell, todo, finished, backend=backend, workers=workers, address=address)
    finally:
        if bar is not None:
            bar.close()
    return [rows[key[cell]] for cell in cells], len(todo)


def sweep_record(configs: EvaluationConfig | Sequence[EvaluationConfig]) -> dict[str, Any]:
    """The resolved configuration of a sweep, as ``config.json`` holds it besides ``run``."""
    configs = [configs] if isinstance(configs, EvaluationConfig) else list(configs)
    resolved = []
    for config in configs:
        stages = config.rules.to_json()
        stages["game"]["replan_every"] = config.to_json()["replan_every"]
        resolved.append({"evaluation": config.to_json(), **stages})
    return resolved[0] if len(resolved) == 1 else {"sweeps": resolved}


def write_config(
    configs: EvaluationConfig | Sequence[EvaluationConfig], out: Path, **run: Any
) -> None:
    """Write the resolved configuration of a sweep as ``out/config.json``."""
    data = {**sweep_record(configs), "run": run}
    atomic_write_text(out / CONFIG_JSON, json.dumps(data, indent=2) + "\n")


def check_sweep_folder(
    configs: EvaluationConfig | Sequence[EvaluationConfig],
    out: str | os.PathLike,
    overwrite: bool = False,
) -> None:
    """Refuse a folder holding another sweep's results (``io.check_run_folder``): a
    ``config.json`` of other settings, or results without one; ``overwrite`` removes them."""
    check_run_folder(
        out,
        (CONFIG_JSON, RESULTS_CSV, RESULTS_JSON, RESULTS_LOG),
        CONFIG_JSON,
        _sweep_settings,
        sweep_record(configs),
        "sweep",
        overwrite,
    )


def _sweep_settings(record: Any) -> dict[str, Any] | None:
    """A sweep's ``config.json`` without its ``run`` (the workers may change on a resume)."""
    if not isinstance(record, dict) or not ({"evaluation", "sweeps"} & set(record)):
        return None
    return {k: v for k, v in record.items() if k != "run"}
