"""Benchmarks of the hot kernels (pytest-benchmark) and the structure of the benchmark report.

No wall-clock thresholds here: the targets live in ``perimeter-defense benchmark``, measured
against baselines in the same process.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from perimeter_defense import benchmark as bench
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.expert import expert_assignment
from perimeter_defense.geometry import payoff_matrix, solve_pairs
from perimeter_defense.scenarios import sample_scenario


def test_solver_speed(benchmark):
    defenders, intruders = bench._random_pairs(10_000, np.random.default_rng(0))
    solve_pairs(defenders[:2], intruders[:2], 1.0)
    theta, payoff = benchmark.pedantic(solve_pairs, args=(defenders, intruders, 1.0), rounds=5)
    assert theta.shape == payoff.shape == (10_000,)


def test_expert_speed(benchmark):
    s = sample_scenario(30, seed=0)
    p = payoff_matrix(s.defenders[0], s.intruders[0], s.radius)
    targets = benchmark.pedantic(expert_assignment, args=(p,), rounds=5)
    assert targets.shape == (30,)


@pytest.fixture(scope="module")
def quick_report():
    return bench.run_benchmarks(quick=True)


@pytest.mark.slow
def test_quick_report_has_every_section_with_numbers(quick_report):
    assert list(quick_report["sections"]) == [s.name for s in bench.SECTIONS]
    for figures in quick_report["sections"].values():
        assert figures
        assert all(isinstance(v, float) and math.isfinite(v) for v in figures.values())
    solver = quick_report["sections"]["solver"]
    for key in ("pairs_per_s", "baseline_pairs_per_s", "speedup_vs_scipy"):
        assert solver[key] > 0
    # the fast solver finds the global maximum, never less than scipy's bounded search
    assert solver["max_payoff_shortfall_vs_scipy"] < 1e-6
    expert = quick_report["sections"]["expert"]
    assert {f"n{n}_total_s" for n in (10, 100, 1000)} <= set(expert)
    assert all(v == 1.0 for k, v in expert.items() if k.endswith("agrees_with_brute_force"))
    game = quick_report["sections"]["game"]
    assert game["expert_10v10_game_steps_per_s"] > 0 and game["greedy_100v100_steps_per_s"] > 0


@pytest.mark.slow
def test_report_lists_every_target_and_round_trips(quick_report, tmp_path):
    text = bench.format_report(quick_report)
    declared = [t for s in bench.SECTIONS for t in s.targets]
    assert len(quick_report["targets"]) == len(declared)
    for target in declared:
        assert target.label in text
    assert text.count("PASS") + text.count("FAIL") == len(declared)
    path = tmp_path / "bench.json"
    bench.write_report(quick_report, path)
    assert json.loads(path.read_text())["sections"] == quick_report["sections"]
    assert [p.name for p in tmp_path.iterdir()] == ["bench.json"]


def test_a_new_section_is_one_function(monkeypatch):
    section = bench.Section(
        "toy",
        "a toy measurement",
        lambda quick: {"answer": 42},
        (bench.Target("answer", 40.0, True, "toy answer"),),
    )
    monkeypatch.setattr(bench, "SECTIONS", list(bench.SECTIONS))
    bench.register_section(section)
    report = bench.run_benchmarks(quick=True, sections=["toy"])
    assert report["sections"] == {"toy": {"answer": 42.0}}
    assert report["targets"][0]["passed"] is True
    assert "PASS  toy answer: 42" in bench.format_report(report)


def test_unknown_section_is_a_user_error():
    with pytest.raises(PerimeterDefenseError, match="unknown benchmark section"):
        bench.run_benchmarks(sections=["nope"])
