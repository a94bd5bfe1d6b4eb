"""Benchmarks of the hot kernels (pytest-benchmark) and the structure of the benchmark report.

No wall-clock thresholds here: the targets live in ``perimeter-defense benchmark``, measured
against baselines in the same process.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments import benchmark as bench
from perimeter_defense.experiments import benchmark_learning as bench_learning
from perimeter_defense.experiments import benchmark_sim as bench_sim
from perimeter_defense.experiments import measure
from perimeter_defense.policies.expert import expert_assignment
from perimeter_defense.sim.payoffs import payoff_matrix
from perimeter_defense.sim.scenarios import sample_scenario
from perimeter_defense.sim.solver import solve_pairs


def test_solver_speed(benchmark):
    defenders, intruders = bench_sim._random_pairs(10_000, np.random.default_rng(0))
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
    # quick mode keeps the team sizes the targets name
    assert {"gnn_n10_act_ms", "gnn_n100_act_ms"} <= set(quick_report["sections"]["learned"])
    assert "projected_sweep_s_one_core" not in quick_report["sections"]["evaluation"]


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
    section = measure.Section(
        "toy",
        "a toy measurement",
        lambda quick: {"answer": 42},
        (measure.Target("answer", 40.0, True, "toy answer"),),
    )
    monkeypatch.setattr(bench, "SECTIONS", list(bench.SECTIONS))
    bench.register_section(section)
    report = bench.run_benchmarks(quick=True, sections=["toy"])
    assert report["sections"] == {"toy": {"answer": 42.0}}
    assert {"cpu_count", "platform", "numpy", "torch"} <= set(report["machine"])
    assert report["started"] <= report["finished"]
    assert report["targets"][0]["passed"] is True
    assert "PASS  toy answer: 42" in bench.format_report(report)


def test_a_section_whose_extra_is_missing_is_skipped_and_the_rest_reported(monkeypatch):
    from perimeter_defense.errors import MissingExtraError

    def needs_extra(quick):
        raise MissingExtraError("toy env", "gymnasium", "env")

    def needs_module(quick):
        raise ModuleNotFoundError("No module named 'nothere'", name="nothere")

    monkeypatch.setattr(bench, "SECTIONS", list(bench.SECTIONS))
    bench.register_section(measure.Section("missing", "needs an extra", needs_extra))
    bench.register_section(measure.Section("module", "needs a module", needs_module))
    bench.register_section(measure.Section("toy", "a toy", lambda quick: {"answer": 1}))
    report = bench.run_benchmarks(quick=True, sections=["missing", "module", "toy"])
    assert report["sections"] == {"toy": {"answer": 1.0}}
    assert set(report["skipped"]) == {"missing", "module"}
    text = bench.format_report(report)
    assert '[missing] skipped: toy env needs gymnasium: pip install -e ".[env]"' in text
    assert "[module] skipped: needs nothere" in text


def test_unknown_section_is_a_user_error():
    with pytest.raises(PerimeterDefenseError, match="unknown benchmark section"):
        bench.run_benchmarks(sections=["nope"])


def _positive(figures: dict, keys) -> None:
    missing = set(keys) - set(figures)
    assert not missing, missing
    for key in keys:
        assert math.isfinite(figures[key]) and figures[key] > 0, (key, figures[key])


@pytest.mark.slow
def test_learned_section_times_both_networks_beside_the_expert():
    figures = bench_learning.learned_section(True, sizes=(10,))
    keys = [
        f"{kind}_n10_{what}"
        for kind in ("gnn", "mlp")
        for what in ("act_ms", "network_ms", "speedup_vs_expert")
    ]
    _positive(figures, keys + ["expert_n10_decision_ms"])


@pytest.mark.slow
def test_datagen_section_projects_the_paper_dataset_and_labels_like_the_batch():
    figures = bench_learning.datagen_section(True, samples=40, baseline_states=1)
    _positive(
        figures,
        [
            "workers",
            "demonstrations_per_s_1_worker",
            "demonstrations_per_s_all_cores",
            "projected_10M_s_1_worker",
            "projected_10M_s_all_cores",
            "demonstrations_per_state",
            "baseline_scipy_demonstrations_per_s",
            "speedup_vs_scipy_loop",
            "baseline_per_state_demonstrations_per_s",
            "speedup_vs_per_state_loop",
        ],
    )
    assert figures["demonstrations_per_state"] <= bench_learning.DATAGEN_TEAM_SIZE
    assert figures["projected_10M_s_1_worker"] == pytest.approx(
        bench_learning.PAPER_DEMONSTRATIONS / figures["demonstrations_per_s_1_worker"]
    )
    # the per-state loop uses the same solver: exactly the same labels
    assert figures["baseline_per_state_labels_agree"] == 1.0
    assert 0.0 <= figures["baseline_scipy_labels_agree"] <= 1.0


@pytest.mark.slow
def test_evaluation_section_times_cells_against_replanning_every_step():
    figures = bench_learning.evaluation_section(True, team_size=4)
    _positive(
        figures,
        [
            "gnn_cell_s",
            "gnn_steps",
            "expert_cell_s",
            "expert_every_step_cell_s",
            "expert_speedup_vs_every_step",
            "gnn_cell_vs_expert_cell",
        ],
    )
    assert figures["team_size"] == 4
    assert figures["expert_replan_every"] > 1
    assert figures["expert_same_captures_as_every_step"] == 1.0


def test_sweep_projection_reproduces_its_model():
    def seconds(n: int, a: float, b: float) -> float:
        return math.sqrt(n / 10) * (a + b * (2 * n + n * n / 10))

    gnn, expert = (0.4, 2e-3), (0.1, 5e-4)
    measured = {
        "gnn": [(n, seconds(n, *gnn)) for n in (100, 20)],
        "expert": [(n, seconds(n, *expert)) for n in (20, 100)],
    }
    cells, total = bench_learning._sweep_projection(measured)
    from perimeter_defense.experiments.evaluation import PAPER_POLICIES, PAPER_SIZES

    assert cells == len(PAPER_POLICIES) * len(PAPER_SIZES) * 10
    # the learned policies and random at gnn's cost; expert and greedy at the expert's
    at_gnn = len(PAPER_POLICIES) - 2
    expected = 10 * sum(at_gnn * seconds(n, *gnn) + 2 * seconds(n, *expert) for n in PAPER_SIZES)
    assert total == pytest.approx(expected)


def test_large_section_plays_whole_games_of_every_policy():
    """The --large section at a small size: one whole game per policy, two-thread gnn."""
    from perimeter_defense.experiments.benchmark import LARGE_SECTIONS, run_benchmarks
    from perimeter_defense.experiments.benchmark_games import large_section

    figures = large_section(False, n=6, policies=("gnn", "expert", "random"))
    for policy in ("gnn", "expert", "random"):
        assert figures[f"{policy}_n6_steps"] > 0
        assert 0 <= figures[f"{policy}_n6_captures"] <= 6
        assert figures[f"{policy}_n6_game_s"] > 0
    assert figures["gnn_n6_two_threads_speedup"] > 0
    assert [s.name for s in LARGE_SECTIONS] == ["large", "huge"]
    with pytest.raises(PerimeterDefenseError, match="unknown benchmark section"):
        run_benchmarks(quick=True, sections=["large"], large=True)  # never with --quick


def test_huge_section_plays_each_game_in_its_own_process():
    """The huge section at small sizes: each game's figures, its peak memory, the ratio."""
    from perimeter_defense.experiments.benchmark_games import huge_section

    figures = huge_section(False, n=12, policies=("random",), baseline_n=6)
    for n in (6, 12):
        assert 0 <= figures[f"random_n{n}_caught"] <= 1
        assert figures[f"random_n{n}_steps"] > 0
        assert 0.05 < figures[f"random_n{n}_peak_gb"] < 20
    assert figures["random_n12_vs_n6"] == pytest.approx(
        figures["random_n12_game_s"] / figures["random_n6_game_s"]
    )
