"""``reproduce``: the paper's experiments end to end, written up as ``REPORT.md``.

The report holds our tables beside the paper's (rules section 8), every figure of the
paper's experiments as PNG (paper Figure 5-10), and a checklist of the paper's claims, each
marked *holds* or *does not hold* with the numbers that decide it (or *not checked* with the
reason, when a policy it needs is unavailable).

Two modes:

- ``quick`` plays the shipped ``gnn`` and ``mlp`` checkpoints. The two figures that need one
  network per setting (demonstration counts, Figure 8; intruders sensed, Figure 10) train
  small networks on small demonstration sets.
- ``full`` regenerates the demonstrations and retrains every network with the library
  functions behind the ``generate`` and ``train`` commands, as the paper did.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments import figures as F
from perimeter_defense.experiments.claims import check_claims
from perimeter_defense.experiments.evaluation import (
    PAPER_POLICIES,
    PAPER_SIZES,
    Cell,
    EvaluationConfig,
    check_policies,
    evaluate,
    play_cell,
)
from perimeter_defense.experiments.figures import plot_top_views, top_view_from_result
from perimeter_defense.experiments.report_text import report_text
from perimeter_defense.experiments.tables import (
    tables_csv,
    tables_markdown,
)
from perimeter_defense.io import atomic_path, atomic_write_text, check_run_folder
from perimeter_defense.policies.registry import make_policy, policy_spec, split_spec
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.presets import preset_options
from perimeter_defense.sim.scenarios import radius_for, sample_scenario

MODES = ("quick", "full")

#: The record of a reproduction's settings, written first (timings and availability last).
RECORD_FILE = "reproduce.json"
#: The files ``reproduce`` writes at the top of its folder (figures and sweeps below it).
REPORT_FILES = ("REPORT.md", RECORD_FILE, "tables.csv", "tables.md", "claims.json")
#: Large sizes of ``reproduce --full`` and their paired games: (N, games).
LARGE_SWEEP = ((200, 10), (500, 5), (1000, 3))
#: Policies played at the large sizes.
LARGE_POLICIES = ("expert", "gnn", "gnn+negotiate", "mlp", "gnn-paper", "greedy", "random")


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``reproduce`` runs; the defaults are the paper's experiments."""

    mode: str = "quick"
    """quick: shipped models; full: regenerate demonstrations and retrain."""
    sizes: tuple[int, ...] = PAPER_SIZES
    """Team sizes of the main sweep (Tables 1-2, Figure 5)."""
    trials: int = 10
    """Seeded games per policy and size in the main sweep."""
    seed: int = 0
    """Trial t uses seed + t."""
    policies: tuple[str, ...] = PAPER_POLICIES
    """Policies of the main sweep; unavailable learned ones are reported and skipped."""
    large: tuple[tuple[int, int], ...] = ()
    """Large team sizes added to the main sweep, each with its own number of paired games
    (full: ``LARGE_SWEEP``), played by ``large_policies``."""
    large_policies: tuple[str, ...] = LARGE_POLICIES
    """Policies of the large sizes (the expert beside every learned row)."""
    snapshot_sizes: tuple[int, ...] = (6, 20, 100)
    """Team sizes of the top views (Figure 6)."""
    endgame_size: int = 20
    """Team size of the end-of-game comparison (Figure 7)."""
    radius_team_size: int = 40
    """Team size of the radius sweep (Figure 9)."""
    radius_factors: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)
    """Dome radii of the radius sweep, in units of the default sqrt(N / 10) (2 m at N = 40)."""
    radius_trials: int = 10
    """Seeded games per radius."""
    radius_policies: tuple[str, ...] = ("gnn-paper", "gnn")
    """Policies of the radius sweep (the first available policy if none of them is)."""
    study_sizes: tuple[int, ...] = (10, 20, 30, 40, 50)
    """Team sizes of the demonstrations and intruders-sensed studies (Figures 8, 10)."""
    study_trials: int = 10
    """Seeded games per size in those studies."""
    demonstrations: tuple[int, ...] = (100, 1000, 10000)
    """Training states of the sample-efficiency study (Figure 8)."""
    sensed: tuple[int, ...] = (1, 3, 5, 10)
    """N_A^f values of the intruders-sensed study (Figure 10)."""
    study_samples: int = 20000
    """States generated for each study dataset (split 60/20/20 by the generator)."""
    study_epochs: int = 20
    """Training epochs of each study network."""
    full_samples: int = 100_000
    """full: states generated for the main gnn and mlp networks."""
    full_epochs: int = 20
    """full: training epochs of the main networks."""
    expert_scale_size: int = 1000
    """Team size at which one expert planning step is timed."""
    preset: str = "default"
    """Scenario and game settings of every game and dataset (``perimeter_defense.sim.presets``)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise PerimeterDefenseError(f"unknown mode {self.mode!r}; choose one of {MODES}")
        preset_options(self.preset)  # an unknown preset is an error before any work
        for name in (
            "sizes",
            "policies",
            "snapshot_sizes",
            "radius_factors",
            "study_sizes",
            "radius_policies",
            "demonstrations",
            "sensed",
        ):
            object.__setattr__(self, name, tuple(getattr(self, name)))
            if not getattr(self, name):
                raise PerimeterDefenseError(f"{name} must not be empty")
        for name in (
            "trials",
            "radius_trials",
            "study_trials",
            "study_samples",
            "study_epochs",
            "full_samples",
            "full_epochs",
            "endgame_size",
            "radius_team_size",
            "expert_scale_size",
        ):
            if getattr(self, name) < 1:
                raise PerimeterDefenseError(f"{name} must be at least 1; got {getattr(self, name)}")
        object.__setattr__(self, "large", tuple((int(n), int(g)) for n, g in self.large))
        for n, games in self.large:
            if n < 1 or games < 1 or n in self.sizes:
                raise PerimeterDefenseError(
                    f"large sizes need N >= 1 outside sizes and games >= 1; got ({n}, {games})"
                )
        object.__setattr__(self, "large_policies", tuple(self.large_policies))
        if any(r <= 0 or not math.isfinite(r) for r in self.radius_factors):
            raise PerimeterDefenseError(
                f"radius_factors must be positive; got {self.radius_factors}"
            )


#: What ``--quick`` changes from the paper-sized defaults to finish in minutes: fewer trials
#: outside the main sweep, and small study networks (3 epochs on a few thousand states).
QUICK_SETTINGS: dict[str, Any] = {
    "radius_trials": 3,
    "study_sizes": (10, 20, 40),
    "study_trials": 3,
    "demonstrations": (100, 300, 1000, 1800),
    "study_samples": 3000,
    "study_epochs": 3,
}


def sized_config(
    mode: str = "quick",
    sizes: Sequence[int] | None = None,
    trials: int | None = None,
    seed: int = 0,
    preset: str = "default",
) -> ReproduceConfig:
    """The paper's experiments, or all of them scaled to the given team sizes and trials.

    With ``sizes``, every sweep stays within them: the top views use the smallest, middle and
    largest size, the end-of-game comparison and the radius sweep the largest size up to 20 and
    40, and the studies of Figures 8 and 10 the sizes from 10 to 50 (all sizes when none
    fall there); tiny sizes also shrink the study networks, so a toy run takes seconds.
    """
    base = ReproduceConfig(mode=mode, seed=seed, preset=preset)
    if mode == "quick":
        base = replace(base, **QUICK_SETTINGS)
    else:  # large teams join the sweep, with fewer games where one game takes minutes
        base = replace(base, large=LARGE_SWEEP)
    changes: dict[str, Any] = {}
    if trials is not None:
        changes.update(
            trials=trials,
            radius_trials=min(trials, base.radius_trials),
            study_trials=min(trials, base.study_trials),
        )
    if sizes is not None:
        sizes = tuple(sorted(set(sizes)))
        middle = sizes[len(sizes) // 2]
        studies = tuple(n for n in sizes if 10 <= n <= 50) or sizes
        changes.update(
            sizes=sizes,
            large=(),  # the sizes asked for are the whole sweep
            snapshot_sizes=tuple(dict.fromkeys((sizes[0], middle, sizes[-1]))),
            endgame_size=max([n for n in sizes if n <= 20] or [sizes[0]]),
            radius_team_size=max([n for n in sizes if n <= 40] or [sizes[0]]),
            study_sizes=studies,
            expert_scale_size=min(base.expert_scale_size, max(10 * sizes[-1], 50)),
        )
        if sizes[-1] < 10:  # a toy run: small networks, two settings per study
            changes.update(
                radius_factors=(1.0, 2.0),
                demonstrations=(40, 120),
                sensed=(1, 3),
                study_samples=200,
                study_epochs=1,
                full_samples=200,
                full_epochs=1,
            )
    return replace(base, **changes)


@dataclass
class _Run:
    out: Path
    config: ReproduceConfig
    workers: int | None
    progress: bool
    overwrite: bool = False
    available: list[str] = field(default_factory=list)
    unavailable: dict[str, str] = field(default_factory=dict)
    checkpoints: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


# ----------------------------------------------------------------------------------------
# the steps


def _claim_folder(run: _Run) -> None:
    """Refuse a folder holding another reproduction's report (``overwrite`` replaces it),
    then record this one's settings first, so that a run cut short resumes as this one."""
    check_run_folder(
        run.out,
        REPORT_FILES,
        RECORD_FILE,
        _reproduce_settings,
        asdict(run.config),
        "reproduction",
        run.overwrite,
    )
    run.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run.out / RECORD_FILE, _record_text({"config": asdict(run.config)}))


def _reproduce_settings(record: Any) -> Any:
    return record.get("config") if isinstance(record, dict) else None


def _record_text(record: dict[str, Any]) -> str:
    return json.dumps(record, indent=1) + "\n"


def _availability(run: _Run) -> None:

    for name in run.config.policies:
        options = {name: run.checkpoints[name]} if name in run.checkpoints else {}
        try:
            check_policies([name], options)
        except PerimeterDefenseError as exc:
            run.unavailable[name] = str(exc)
        else:
            run.available.append(name)
    if not run.available:
        raise PerimeterDefenseError(
            "no policy of the sweep is available: " + "; ".join(run.unavailable.values())
        )


def _sweep(
    run: _Run, name: str, config: EvaluationConfig | list[EvaluationConfig]
) -> list[dict[str, Any]]:
    start = time.perf_counter()
    result = evaluate(
        config,
        run.out / "sweeps" / name,
        workers=run.workers,
        progress=run.progress,
        overwrite=run.overwrite,
    )
    run.timings[name] = time.perf_counter() - start
    return result.rows


def _import_library(module: str, names: Sequence[str]):
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise PerimeterDefenseError(
            f"this step needs {module} ({exc}); it is not installed"
        ) from None
    missing = [n for n in names if not hasattr(mod, n)]
    if missing:
        raise PerimeterDefenseError(f"{module} lacks {', '.join(missing)}, which this step needs")
    return mod


def _train_network(
    run: _Run,
    tag: str,
    samples: int,
    epochs: int,
    model: str,
    n_intruder_features: int = 10,
    max_train_samples: int | None = None,
) -> tuple[str, int]:
    """Generate (or reuse) a demonstration set and train one network.

    Returns the best checkpoint and the number of training states it saw.
    """
    datagen = _import_library("perimeter_defense.learn.datagen", ("DatagenConfig", "generate"))
    training = _import_library("perimeter_defense.learn.training", ("TrainConfig", "train"))
    data = run.out / "work" / f"data-{samples}-nf{n_intruder_features}"
    datagen.generate(
        datagen.DatagenConfig.make(
            preset=run.config.preset,
            samples=samples,
            seed=run.config.seed,
            n_intruder_features=n_intruder_features,
            shard_size=min(2000, samples),
        ),
        data,
        workers=run.workers or os.cpu_count() or 1,
        progress=run.progress,
        overwrite=run.overwrite,
    )
    result = training.train(
        data,
        run.out / "work" / f"train-{tag}",
        training.TrainConfig(
            model=model, epochs=epochs, seed=run.config.seed, max_train_samples=max_train_samples
        ),
        progress=run.progress,
        overwrite=run.overwrite,
    )
    return str(result["best"]), int(result["train_samples"])


def _full_models(run: _Run) -> None:
    start = time.perf_counter()
    cfg = run.config
    # the paper's recipe retrains the paper's networks; gnn keeps its shipped DAgger network
    for policy, model in (("gnn-paper", "gnn-paper"), ("mlp-paper", "mlp-paper")):
        if policy in cfg.policies:
            run.checkpoints[policy], _ = _train_network(
                run, policy, cfg.full_samples, cfg.full_epochs, model
            )
    run.timings["retrain"] = time.perf_counter() - start


def _top_views(run: _Run) -> dict[str, Any]:

    cfg = run.config
    figures: dict[str, Any] = {}
    policy = "gnn" if "gnn" in run.available else run.available[0]
    panels = [_top_view(_cell(run, policy, n, cfg.seed)) for n in cfg.snapshot_sizes]
    figures["fig6_top_views"] = plot_top_views(
        panels, title=f"{policy}: top views at the end of the game (paper Figure 6)"
    )
    end = [p for p in ("gnn", "greedy", "random", "mlp") if p in run.available]
    panels = [_top_view(_cell(run, p, cfg.endgame_size, cfg.seed)) for p in end]
    figures["fig7_endgames"] = plot_top_views(
        panels,
        ncols=min(2, len(panels)),
        title=f"the same {cfg.endgame_size} vs {cfg.endgame_size} game at its end (paper Figure 7)",
    )
    return figures


def _top_view(cell: Cell):
    """Play ``cell`` with snapshots and keep its last instant as a figure panel."""

    result = play_cell(cell, record=True, record_every=25)
    captures = int(result.captures[0])
    title = (
        f"{cell.policy}: {cell.team_size} vs {result.outcome.shape[1]}, "
        f"{captures} capture{'' if captures == 1 else 's'}"
    )
    return top_view_from_result(result, title)


def _cell(run: _Run, policy: str, n: int, seed: int, **options: Any) -> Cell:
    return Cell.make(
        policy,
        n,
        seed,
        replan_every=policy_spec(policy).replan_every,
        checkpoint=run.checkpoints.get(policy),
        preset=run.config.preset,
        **options,
    )


def _radius_rows(run: _Run) -> list[dict[str, Any]]:

    cfg = run.config
    policies = tuple(p for p in cfg.radius_policies if p in run.available) or (run.available[0],)
    return _sweep(
        run,
        "radius",
        [
            EvaluationConfig.make(
                preset=cfg.preset,
                policies=policies,
                sizes=(cfg.radius_team_size,),
                trials=cfg.radius_trials,
                seed=cfg.seed,
                radius=factor * radius_for(cfg.radius_team_size),
                checkpoints={p: run.checkpoints[p] for p in policies if p in run.checkpoints},
            )
            for factor in cfg.radius_factors
        ],
    )


def _study_rows(run: _Run) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows of the sample-efficiency and intruders-sensed studies (gnn networks trained here)."""
    cfg = run.config
    # the generator keeps 60% of the states for training: enough for the largest count
    samples = max(cfg.study_samples, math.ceil(max(cfg.demonstrations) / 0.6) + 1)
    start = time.perf_counter()
    demos: dict[str, int] = {}
    for count in cfg.demonstrations:
        ckpt, used = _train_network(
            run,
            f"gnn-demos-{count}",
            samples,
            cfg.study_epochs,
            "gnn-paper",
            max_train_samples=count,
        )
        demos[ckpt] = used
    sensed: dict[int, str] = {}
    for k in cfg.sensed:
        sensed[k], _ = _train_network(
            run, f"gnn-nf{k}", samples, cfg.study_epochs, "gnn-paper", n_intruder_features=k
        )
    run.timings["study networks"] = time.perf_counter() - start

    def study(checkpoint: str, k: int = 10) -> EvaluationConfig:
        return EvaluationConfig.make(
            preset=cfg.preset,
            policies=("gnn-paper",),
            sizes=cfg.study_sizes,
            trials=cfg.study_trials,
            seed=cfg.seed,
            n_intruder_features=k,
            checkpoints={"gnn-paper": checkpoint},
        )

    configs = [study(c) for c in demos] + [study(c, k) for k, c in sensed.items()]
    rows = _sweep(run, "studies", configs)
    demo_rows = [
        {**r, "demonstrations": demos[r["checkpoint"]]}
        for r in rows
        if r["checkpoint"] in demos and r["n_intruder_features"] == 10
    ]
    sensed_rows = [
        r
        for r in rows
        if r["checkpoint"] in sensed.values()
        and sensed.get(r["n_intruder_features"]) == r["checkpoint"]
    ]
    return demo_rows, sensed_rows


def _expert_scale(run: _Run) -> tuple[float, int]:
    """Seconds of one expert planning step (payoffs and matching) at the configured size."""

    n = run.config.expert_scale_size
    game = Game(sample_scenario(n, seed=run.config.seed))
    policy = make_policy("expert")
    start = time.perf_counter()
    targets = policy.act(game)
    return time.perf_counter() - start, int((targets >= 0).sum())


# ----------------------------------------------------------------------------------------
# the report


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


def reproduce(
    config: ReproduceConfig | None = None,
    out: str | os.PathLike = "report",
    workers: int | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> Path:
    """Run the experiments of ``config`` (default ``sized_config("quick")``) and write
    ``out/REPORT.md``; returns its path.

    Sweeps resume from their results logs, so an interrupted ``reproduce`` rerun with the
    same configuration only plays the games it had not finished. A folder holding another
    configuration's report is refused before any work, unless ``overwrite`` replaces it (and
    every sweep, dataset part and training run of it that another configuration made).
    """

    start = time.perf_counter()
    config = config if config is not None else sized_config("quick")
    out = Path(out)
    run = _Run(out, config, workers, progress, overwrite)
    _claim_folder(run)
    if config.mode == "full":
        _full_models(run)
    _availability(run)
    policies = tuple(p for p in config.policies if p in run.available)
    large = tuple(p for p in config.large_policies if split_spec(p)[0] in run.available)
    plan = [(policies, config.sizes, config.trials)]
    if large:  # each large size with its own number of paired games
        plan += [(large, (n,), games) for n, games in config.large]
    sweeps = []
    for chosen, sizes, trials in plan:
        bases = {split_spec(p)[0] for p in chosen}
        sweeps.append(
            EvaluationConfig.make(
                preset=config.preset,
                policies=chosen,
                sizes=sizes,
                trials=trials,
                seed=config.seed,
                checkpoints={b: run.checkpoints[b] for b in bases if b in run.checkpoints},
            )
        )
    main = _sweep(run, "main", sweeps if len(sweeps) > 1 else sweeps[0])
    rows: dict[str, list[dict[str, Any]]] = {"main": main}
    figs: dict[str, Any] = {
        "fig5_fraction_by_team_size": F.plot_fraction_by_team_size(
            main, title="fraction of intruders caught (paper Figure 5)"
        )
    }
    figs.update(_top_views(run))
    rows["radius"] = _radius_rows(run)
    figs["fig9_fraction_by_radius"] = F.plot_fraction_by_radius(
        rows["radius"],
        title=f"N = {config.radius_team_size}: fraction caught by perimeter radius"
        " (paper Figure 9)",
    )
    try:
        demo_rows, sensed_rows = _study_rows(run)
    except PerimeterDefenseError as exc:
        run.notes.append(f"The studies of Figures 8 and 10 did not run: {exc}")
    else:
        rows["demonstrations"], rows["sensed"] = demo_rows, sensed_rows
        figs["fig8_sample_efficiency"] = F.plot_sample_efficiency(
            demo_rows, title="gnn: fraction caught by training states (paper Figure 8)"
        )
        figs["fig10_fraction_by_sensed"] = F.plot_fraction_by_sensed(
            sensed_rows, title="gnn: fraction caught by intruders sensed (paper Figure 10)"
        )
    seconds, assigned = _expert_scale(run)
    claims = check_claims(rows, run.unavailable, (config.expert_scale_size, seconds, assigned))

    figure_dir = out / "figures"
    for name, fig in figs.items():
        _save(fig, figure_dir / f"{name}.png")
    atomic_write_text(out / "tables.csv", tables_csv(main))
    atomic_write_text(out / "tables.md", tables_markdown(main))
    atomic_write_text(out / "claims.json", json.dumps([asdict(c) for c in claims], indent=1) + "\n")
    run.timings["total"] = time.perf_counter() - start
    order = sorted(figs, key=lambda name: int(name[3:].split("_")[0]))
    text = report_text(run, rows, order, claims)
    path = out / "REPORT.md"
    atomic_write_text(path, text)
    atomic_write_text(
        out / RECORD_FILE,
        _record_text(
            {
                "config": asdict(config),
                "timings": run.timings,
                "available": run.available,
                "unavailable": run.unavailable,
                "checkpoints": run.checkpoints,
            }
        ),
    )
    return path
