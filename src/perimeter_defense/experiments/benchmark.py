"""Speed measurements, each beside a baseline measured in the same process.

``perimeter-defense benchmark`` runs every :class:`Section` of :data:`SECTIONS` in order and
prints its figures, then checks the :class:`Target` s the sections declare (pass/fail). Ratios
against a baseline are the meaningful numbers: both sides are timed on the same machine, in
the same process, minutes apart, so machine speed and load mostly cancel.

The sections: the one-on-one solver, the expert, the game loop, the learned policies'
decision latency, demonstration generation and one evaluation cell. Adding a measurement
means writing a function ``(quick: bool) -> dict[str, float]`` that returns flat
numeric figures, and appending ``Section(name, description, function, targets)`` to
:data:`SECTIONS` (or calling :func:`register_section` from the module that owns the code
being measured). ``quick=True`` must keep a section to a few seconds.
"""

from __future__ import annotations

import os
import platform
import time
from datetime import datetime, timezone

import numpy as np

from perimeter_defense.errors import MissingExtraError, PerimeterDefenseError
from perimeter_defense.experiments.benchmark_benchmarl import SECTION as BENCHMARL_SECTION
from perimeter_defense.experiments.benchmark_env import SECTION as ENV_SECTION
from perimeter_defense.experiments.benchmark_games import (
    HUGE_SIZE,
    LARGE_SIZE,
    huge_section,
    large_section,
)
from perimeter_defense.experiments.benchmark_learning import (
    datagen_section,
    evaluation_section,
    learned_section,
)
from perimeter_defense.experiments.benchmark_scaling import scaling_section
from perimeter_defense.experiments.benchmark_sim import expert_section, game_section, solver_section
from perimeter_defense.experiments.measure import Section, Target

# ----------------------------------------------------------------------------------------
# timing helpers


# ----------------------------------------------------------------------------------------
# sections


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
    ENV_SECTION,
    BENCHMARL_SECTION,
    Section(
        "learned",
        "learned policies: one decision of a whole team (act = perception + candidate payoffs"
        " + network) vs the expert's (payoffs + matching), same state",
        learned_section,
        (Target("gnn_n100_act_ms", 10.0, False, "gnn decision at N = 100", "ms"),),
    ),
    Section(
        "datagen",
        "demonstrations (labelled defender decisions) per second, 10-vs-10 initial states,"
        " vs labelling one state at a time",
        datagen_section,
        (
            Target(
                "projected_10M_s_all_cores",
                900.0,
                False,
                "10 million demonstrations on every core",
                "s",
            ),
        ),
    ),
    Section(
        "scaling",
        "per-step cost of the game alone and of each policy by team size, one core, sparse"
        " path vs the dense reference (timed up to N = 1000), log-log exponent from N = 100",
        scaling_section,
        (
            Target("exponent_max", 1.2, False, "largest per-step exponent (not expert)", ""),
            Target("speedup_n100_min", 3.0, True, "100-vs-100 step, sparse vs dense", "x"),
        ),
    ),
    Section(
        "evaluation",
        "one evaluation cell (a whole seeded game): gnn, expert at its default re-planning"
        " vs every step",
        evaluation_section,
        (
            Target(
                "expert_speedup_vs_every_step",
                1.0,
                True,
                "expert cell, default re-planning vs every step",
                "x",
            ),
        ),
    ),
]


#: Sections run only when asked for (``--large``): whole games at large N, minutes each at
#: N = 1000 and tens of minutes at N = 10,000.
LARGE_SECTIONS: list[Section] = [
    Section(
        "large",
        f"whole {LARGE_SIZE}-vs-{LARGE_SIZE} games, one per policy at its default re-planning,"
        " one core; gnn also on two threads",
        large_section,
        (
            Target(f"gnn_n{LARGE_SIZE}_game_s", 120.0, False, "one gnn game at N = 1000", "s"),
            Target(
                f"expert_n{LARGE_SIZE}_game_s", 300.0, False, "one expert game at N = 1000", "s"
            ),
            Target(
                f"gnn_n{LARGE_SIZE}_two_threads_speedup",
                1.6,
                True,
                "gnn game, two threads vs one",
                "x",
            ),
        ),
    ),
    Section(
        "huge",
        f"whole {HUGE_SIZE:,}-vs-{HUGE_SIZE:,} games of gnn and random, each in a fresh process"
        f" (peak memory), against the same policy's {LARGE_SIZE}-vs-{LARGE_SIZE} game",
        huge_section,
        (
            Target(f"gnn_n{HUGE_SIZE}_game_s", 1800.0, False, "one gnn game at N = 10,000", "s"),
            Target(f"gnn_n{HUGE_SIZE}_peak_gb", 4.0, False, "peak memory, gnn at N = 10,000", "GB"),
        ),
    ),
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
    import torch

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "torch": torch.__version__,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def run_benchmarks(
    quick: bool = False, sections: list[str] | None = None, large: bool = False
) -> dict:
    """Run the benchmark sections and check their targets.

    Args:
        quick: smaller sizes (a few seconds per section).
        sections: names of the sections to run; default all of :data:`SECTIONS`.
        large: also run :data:`LARGE_SECTIONS` (whole games at large N; not with ``quick``).

    Returns:
        ``{"quick", "started", "finished", "machine", "sections": {name: figures},
        "seconds": {name: s}, "skipped": {name: why} (sections whose optional dependency is
        missing),
        "targets": [{"section", "figure", "label", "value", "threshold", "at_least",
        "unit", "passed"}]}``, JSON-ready.
    """
    available = SECTIONS + (LARGE_SECTIONS if large and not quick else [])
    chosen = available if sections is None else [s for s in available if s.name in sections]
    if sections is not None:
        unknown = sorted(set(sections) - {s.name for s in available})
        if unknown:
            raise PerimeterDefenseError(
                f"unknown benchmark section {unknown[0]!r}; choose from "
                f"{', '.join(s.name for s in available)}"
            )
    report: dict = {
        "quick": quick,
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": _machine(),
        "sections": {},
        "seconds": {},
        "skipped": {},
        "targets": [],
    }
    for section in chosen:
        start = time.perf_counter()
        try:
            figures = {key: float(value) for key, value in section.run(quick).items()}
        except MissingExtraError as exc:  # an optional dependency: the other sections still run
            report["skipped"][section.name] = str(exc)
            continue
        except ModuleNotFoundError as exc:
            report["skipped"][section.name] = f"needs {exc.name}, which is not installed"
            continue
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
    report["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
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
    descriptions = {s.name: s.description for s in SECTIONS + LARGE_SECTIONS}
    for name, figures in report["sections"].items():
        seconds = report.get("seconds", {}).get(name)
        lines.append("")
        lines.append(
            f"[{name}] {descriptions.get(name, '')}"
            + (f" ({seconds:.1f} s)" if seconds is not None else "")
        )
        width = max((len(k) for k in figures), default=0)
        lines.extend(f"  {key:<{width}}  {_number(value)}" for key, value in figures.items())
    for name, why in report.get("skipped", {}).items():
        lines.append("")
        lines.append(f"[{name}] skipped: {why}")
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

    from perimeter_defense.io import atomic_write_text

    atomic_write_text(path, json.dumps(report, indent=2, allow_nan=False) + "\n")
