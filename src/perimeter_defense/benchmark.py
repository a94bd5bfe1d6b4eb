"""Speed measurements, each beside a baseline measured in the same process.

``perimeter-defense benchmark`` runs every :class:`Section` of :data:`SECTIONS` in order and
prints its figures, then checks the :class:`Target` s the sections declare (pass/fail). Ratios
against a baseline are the meaningful numbers: both sides are timed on the same machine, in
the same process, minutes apart, so machine speed and load mostly cancel.

Adding a measurement (learned-policy latency, data-generation throughput, an evaluation
cell, ...) means writing a function ``(quick: bool) -> dict[str, float]`` that returns flat
numeric figures, and appending ``Section(name, description, function, targets)`` to
:data:`SECTIONS` (or calling :func:`register_section` from the module that owns the code
being measured). ``quick=True`` must keep a section to a few seconds.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from functools import partial
from typing import TypeVar

import numpy as np

from .errors import PerimeterDefenseError

Figures = dict[str, float]
T = TypeVar("T")


@dataclass(frozen=True)
class Target:
    """A threshold a measured figure must meet."""

    figure: str
    """Name of the figure in its section's result."""
    threshold: float
    """Value the figure is compared with."""
    at_least: bool
    """``True``: the figure must be >= the threshold; ``False``: strictly below it."""
    label: str
    """What the target means, for the report."""
    unit: str = ""
    """Unit shown beside the numbers."""

    def passed(self, value: float) -> bool:
        return value >= self.threshold if self.at_least else value < self.threshold


@dataclass(frozen=True)
class Section:
    """One named group of measurements."""

    name: str
    """Key of the section in the report."""
    description: str
    """One line shown above the section's figures."""
    run: Callable[[bool], Figures]
    """``run(quick)`` -> flat numeric figures."""
    targets: tuple[Target, ...] = ()
    """Thresholds on this section's figures."""


# ----------------------------------------------------------------------------------------
# timing helpers


def _timed(fn: Callable[[], T], repeat: int = 1) -> tuple[float, T]:
    """Smallest wall-clock time of ``repeat`` calls of ``fn`` (s), the least disturbed run,
    and the value of the last call."""
    best = float("inf")
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - start)
    return best, value


def _best_time(fn: Callable[[], object], repeat: int) -> float:
    """Smallest wall-clock time of ``repeat`` calls of ``fn`` (s)."""
    return _timed(fn, repeat)[0]


def _random_pairs(count: int, rng: np.random.Generator, radius: float = 1.0):
    """``count`` random defender-intruder pairs: defenders uniform on the dome, intruders at
    distances uniform in ``(R, 5 sqrt(2) R)``, the paper's arena corner to corner."""
    defenders = np.stack(
        [rng.uniform(-np.pi, np.pi, count), np.arcsin(rng.uniform(0.0, 1.0, count))], axis=-1
    )
    r = radius * rng.uniform(1.0 + 1e-9, 5.0 * np.sqrt(2.0), count)
    a = rng.uniform(-np.pi, np.pi, count)
    return defenders, np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


# ----------------------------------------------------------------------------------------
# sections


def solver_section(quick: bool) -> Figures:
    """One-on-one solver throughput (single-threaded numba kernel) against per-pair scipy."""
    from .geometry import solve_pair_scipy, solve_pairs

    rng = np.random.default_rng(0)
    count = 200_000 if quick else 1_000_000
    baseline_count = 50 if quick else 300
    defenders, intruders = _random_pairs(count, rng)
    solve_pairs(defenders[:8], intruders[:8], 1.0, validate=False)  # compile or load the kernel
    fast = _best_time(
        lambda: solve_pairs(defenders, intruders, 1.0, validate=False, parallel=False),
        1 if quick else 3,
    )
    fast_validated = _best_time(lambda: solve_pairs(defenders, intruders, 1.0, parallel=False), 1)
    _, payoff = solve_pairs(defenders[:baseline_count], intruders[:baseline_count], 1.0)
    reference = np.empty(baseline_count)

    def baseline() -> None:
        for k in range(baseline_count):
            reference[k] = solve_pair_scipy(defenders[k], intruders[k], 1.0)[1]

    slow = _best_time(baseline, 1)
    pairs_per_s = count / fast
    baseline_pairs_per_s = baseline_count / slow
    return {
        "pairs": count,
        "seconds": fast,
        "pairs_per_s": pairs_per_s,
        "pairs_per_s_validated": count / fast_validated,
        "baseline_pairs": baseline_count,
        "baseline_pairs_per_s": baseline_pairs_per_s,
        "speedup_vs_scipy": pairs_per_s / baseline_pairs_per_s,
        # accuracy beside speed: scipy's bounded search can find a local maximum only, so
        # the fast solver should never fall short of it (shortfall ~ 0), and may exceed it
        "max_payoff_shortfall_vs_scipy": float(np.max(reference - payoff)),
        "max_payoff_excess_vs_scipy": float(np.max(payoff - reference)),
    }


def expert_section(quick: bool) -> Figures:
    """Expert time (payoffs plus matching) at n = 10, 100, 1000; brute force at n <= 8.

    The payoffs are those the expert policy computes (pairs that can be negative, on every
    core); the full matrix is timed beside them for reference.
    """
    from .expert import brute_force_assignment, expert_assignment, matching_score
    from .geometry import negative_payoffs, payoff_matrix
    from .scenarios import sample_scenario

    figures: Figures = {}
    warm = sample_scenario(2, seed=0)
    expert_assignment(payoff_matrix(warm.defenders[0], warm.intruders[0], warm.radius))
    negative_payoffs(warm.defenders, warm.intruders, np.ones((1, 2, 2), bool), warm.radius)
    for n in (10, 100, 1000):
        s = sample_scenario(n, seed=n)
        repeat = 1 if (quick or n == 1000) else 5
        allowed = np.ones((1, n, n), dtype=bool)
        # what the expert policy computes: only pairs whose radial bound can be negative
        payoff_s, p = _timed(
            partial(negative_payoffs, s.defenders, s.intruders, allowed, s.radius), repeat
        )
        match_s, _ = _timed(partial(expert_assignment, p[0]), repeat)
        full_s, _ = _timed(
            partial(payoff_matrix, s.defenders[0], s.intruders[0], s.radius), repeat
        )
        figures[f"n{n}_payoff_s"] = payoff_s
        figures[f"n{n}_full_payoff_matrix_s"] = full_s
        figures[f"n{n}_pairs_solved_share"] = float(np.isfinite(p).mean())
        figures[f"n{n}_matching_s"] = match_s
        figures[f"n{n}_total_s"] = payoff_s + match_s
    for n in (4, 5, 6) if quick else (6, 7, 8):
        s = sample_scenario(n, seed=n)
        p = payoff_matrix(s.defenders[0], s.intruders[0], s.radius)
        fast, targets = _timed(partial(expert_assignment, p), 20)
        slow, reference = _timed(partial(brute_force_assignment, p), 1 if n >= 8 else 3)
        same = matching_score(p, targets)
        ref = matching_score(p, reference)
        figures[f"n{n}_brute_force_s"] = slow
        figures[f"n{n}_speedup_vs_brute_force"] = slow / fast
        figures[f"n{n}_agrees_with_brute_force"] = float(
            same[0] == ref[0] and abs(same[1] - ref[1]) <= 1e-9 * max(1.0, abs(ref[1]))
        )
    return figures


def game_section(quick: bool) -> Figures:
    """Game steps per second: a batch of 10-vs-10 games, and one 100-vs-100 game."""
    from .game import GameConfig, play
    from .policies import ExpertPolicy, GreedyPolicy
    from .scenarios import sample_scenario

    figures: Figures = {}
    batch = 8 if quick else 32
    # the batch plays complete games; the big game a fixed stretch of simulated time
    small_config = GameConfig(t_max=2.0) if quick else GameConfig()
    big_config = GameConfig(t_max=0.5 if quick else 3.0)
    small = sample_scenario(10, seed=0, games=batch)
    big = sample_scenario(100, seed=0)
    # the classes, not make_policy: the registry would import the learned policies (torch)
    for name, policy in (("expert", ExpertPolicy), ("greedy", GreedyPolicy)):
        play(sample_scenario(10, seed=0, games=2), policy(), GameConfig(t_max=0.05))
        start = time.perf_counter()
        result = play(small, policy(), small_config)
        seconds = time.perf_counter() - start
        figures[f"{name}_10v10_batch"] = batch
        figures[f"{name}_10v10_seconds"] = seconds
        figures[f"{name}_10v10_batch_steps_per_s"] = int(result.steps.max()) / seconds
        figures[f"{name}_10v10_game_steps_per_s"] = int(result.steps.sum()) / seconds
        start = time.perf_counter()
        result = play(big, policy(), big_config)
        seconds = time.perf_counter() - start
        figures[f"{name}_100v100_steps"] = int(result.steps.max())
        figures[f"{name}_100v100_steps_per_s"] = int(result.steps.max()) / seconds
    return figures


#: Benchmark sections, run in this order. Append to add a measurement (see the module doc).
SECTIONS: list[Section] = [
    Section(
        "solver",
        "one-on-one solver, single-threaded, vs per-pair scipy.optimize",
        solver_section,
        (
            Target("pairs_per_s", 1e6, True, "solver throughput", "pairs/s"),
            Target("speedup_vs_scipy", 100.0, True, "solver vs per-pair scipy", "x"),
        ),
    ),
    Section(
        "expert",
        "expert: payoff matrix + maximum matching; brute force at small n",
        expert_section,
        (Target("n1000_total_s", 1.0, False, "expert at n = 1000", "s"),),
    ),
    Section("game", "batched game loop, steps per second", game_section),
]


def register_section(section: Section) -> None:
    """Add ``section`` to :data:`SECTIONS` (replacing one of the same name)."""
    for k, existing in enumerate(SECTIONS):
        if existing.name == section.name:
            SECTIONS[k] = section
            return
    SECTIONS.append(section)


# ----------------------------------------------------------------------------------------
# report


def _machine() -> dict[str, object]:
    import numba
    import scipy

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def run_benchmarks(quick: bool = False, sections: list[str] | None = None) -> dict:
    """Run the benchmark sections and check their targets.

    Args:
        quick: smaller sizes (a few seconds per section).
        sections: names of the sections to run; default all of :data:`SECTIONS`.

    Returns:
        ``{"quick", "started", "machine", "sections": {name: figures}, "seconds": {name: s},
        "targets": [{"section", "figure", "label", "value", "threshold", "at_least",
        "unit", "passed"}]}``, JSON-ready.
    """
    chosen = SECTIONS if sections is None else [s for s in SECTIONS if s.name in sections]
    if sections is not None:
        unknown = sorted(set(sections) - {s.name for s in SECTIONS})
        if unknown:
            raise PerimeterDefenseError(
                f"unknown benchmark section {unknown[0]!r}; choose from "
                f"{', '.join(s.name for s in SECTIONS)}"
            )
    report: dict = {
        "quick": quick,
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": _machine(),
        "sections": {},
        "seconds": {},
        "targets": [],
    }
    for section in chosen:
        start = time.perf_counter()
        figures = {key: float(value) for key, value in section.run(quick).items()}
        report["seconds"][section.name] = time.perf_counter() - start
        report["sections"][section.name] = figures
        for target in section.targets:
            value = figures[target.figure]
            report["targets"].append(
                {
                    "section": section.name,
                    "figure": target.figure,
                    "label": target.label,
                    "value": value,
                    "threshold": target.threshold,
                    "at_least": target.at_least,
                    "unit": target.unit,
                    "passed": target.passed(value),
                }
            )
    return report


def _number(value: float) -> str:
    if value != value:
        return "nan"
    if value == int(value) and abs(value) < 1e9:
        return f"{int(value)}"
    if abs(value) >= 1e4 or abs(value) < 1e-3:
        return f"{value:.3e}"
    return f"{value:.4g}"


def format_report(report: dict) -> str:
    """The report as readable text: each section's figures, then the targets with pass/fail."""
    machine = report.get("machine", {})
    lines = [
        f"benchmark{' (quick)' if report.get('quick') else ''}, {report.get('started', '')}, "
        f"{machine.get('cpu_count', '?')} CPUs, load {machine.get('load_average_1min', '?')}"
    ]
    descriptions = {s.name: s.description for s in SECTIONS}
    for name, figures in report["sections"].items():
        seconds = report.get("seconds", {}).get(name)
        lines.append("")
        lines.append(
            f"[{name}] {descriptions.get(name, '')}"
            + (f" ({seconds:.1f} s)" if seconds is not None else "")
        )
        width = max((len(k) for k in figures), default=0)
        lines.extend(f"  {key:<{width}}  {_number(value)}" for key, value in figures.items())
    if report["targets"]:
        lines.append("")
        lines.append("targets")
        for t in report["targets"]:
            sign = ">=" if t["at_least"] else "<"
            unit = f" {t['unit']}" if t["unit"] else ""
            lines.append(
                f"  {'PASS' if t['passed'] else 'FAIL'}  {t['label']}: "
                f"{_number(t['value'])}{unit} (target {sign} {_number(t['threshold'])}"
                f"{unit})"
            )
    return "\n".join(lines)


def write_report(report: dict, path: str | os.PathLike) -> None:
    """Write the report as JSON, atomically."""
    import json

    from .io import atomic_write_text

    atomic_write_text(path, json.dumps(report, indent=2, allow_nan=False) + "\n")
