"""Tables from a small hand-made results file, checked against values worked out by hand."""

from __future__ import annotations

import math

import pytest

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments import tables
from perimeter_defense.experiments.results import load_rows

# policy, N, seed, captures; every game is N vs N
GAMES = [
    ("gnn", 2, 0, 1),
    ("gnn", 2, 1, 2),
    ("expert", 2, 0, 2),
    ("expert", 2, 1, 2),
    ("greedy", 2, 0, 1),
    ("greedy", 2, 1, 0),
    ("gnn", 20, 0, 10),
    ("gnn", 20, 1, 12),
    ("greedy", 20, 0, 8),
    ("greedy", 20, 1, 3),
    ("greedy", 20, 2, 20),  # seed 2: no gnn pair
]


@pytest.fixture
def rows(tmp_path):
    path = tmp_path / "results.csv"
    lines = ["policy,team_size,n_intruders,seed,captures,intrusions,unresolved"]
    lines += [f"{p},{n},{n},{s},{c},{n - c},0" for p, n, s, c in GAMES]
    path.write_text("\n".join(lines) + "\n")
    return load_rows(path)


def _acc(rows, policy, n):
    return next(a for a in tables.accuracies(rows) if a.policy == policy and a.team_size == n)


def test_absolute_accuracy_is_captures_over_n_with_mean_and_std_over_trials(rows):
    gnn2 = _acc(rows, "gnn", 2)  # 1/2 and 2/2
    assert (gnn2.trials, gnn2.captures, gnn2.intruders) == (2, 3, 4)
    assert gnn2.absolute_mean == pytest.approx(0.75) and gnn2.absolute_std == pytest.approx(0.25)
    assert gnn2.fraction_mean == pytest.approx(0.75)
    gnn20 = _acc(rows, "gnn", 20)  # 0.5 and 0.6
    assert gnn20.absolute_mean == pytest.approx(0.55) and gnn20.absolute_std == pytest.approx(0.05)
    greedy20 = _acc(rows, "greedy", 20)  # 0.4, 0.15, 1.0
    assert greedy20.absolute_mean == pytest.approx(31 / 60)
    assert greedy20.absolute_std == pytest.approx(
        math.sqrt(((0.4 - 31 / 60) ** 2 + (0.15 - 31 / 60) ** 2 + (1.0 - 31 / 60) ** 2) / 3)
    )


def test_comparative_accuracy_is_a_ratio_of_total_captures_over_paired_trials(rows):
    comp = {(c.other, c.team_size): c for c in tables.comparisons(rows, "gnn")}
    assert comp[("expert", 2)].ratio == pytest.approx(3 / 4)
    assert comp[("greedy", 2)].ratio == pytest.approx(3 / 1)
    assert comp[("greedy", 20)].trials == 2  # seed 2 has no gnn game
    assert comp[("greedy", 20)].ratio == pytest.approx(22 / 11)
    assert ("expert", 20) not in comp


def test_small_and_large_scale_tables_as_markdown_beside_the_paper(rows):
    small, large = tables.accuracy_tables(rows)
    assert small.sizes == (2,) and large.sizes == (20,)
    md = tables.tables_markdown(rows)
    assert "| Absolute accuracy (gnn vs. N) | 0.75 ± 0.25 (0.40) |" in md
    assert "| Comparative accuracy (gnn vs. expert) | 0.75 (0.80) |" in md
    assert "| Comparative accuracy (gnn vs. greedy) | 3.00 (1.14) |" in md
    assert "| Comparative accuracy (gnn vs. greedy) | 2.00 (1.13) |" in md
    assert "| expert | 1.00 ± 0.00 (0.50) | - |" in md


def test_tables_as_tidy_csv(rows, tmp_path):
    md_path, csv_path = tables.write_tables(rows, tmp_path)
    assert md_path.read_text() == tables.tables_markdown(rows)
    import csv

    lines = list(csv.DictReader(csv_path.open()))
    hit = [
        r
        for r in lines
        if r["metric"] == "comparative" and r["other"] == "greedy" and r["team_size"] == "20"
    ]
    assert len(hit) == 1 and float(hit[0]["value"]) == pytest.approx(2.0)
    assert float(hit[0]["paper"]) == pytest.approx(1.13)
    frac = [
        r
        for r in lines
        if r["metric"] == "fraction" and r["policy"] == "gnn" and r["team_size"] == "2"
    ]
    assert float(frac[0]["value"]) == pytest.approx(0.75) and frac[0]["scale"] == "small"


def test_a_policy_without_captures_gives_an_infinite_ratio():
    rows = [
        {"policy": "gnn", "team_size": 4, "seed": 0, "captures": 2},
        {"policy": "random", "team_size": 4, "seed": 0, "captures": 0},
    ]
    (comp,) = tables.comparisons(rows)
    assert math.isinf(comp.ratio)
    assert "inf" in tables.tables_markdown(rows)


def test_paper_numbers_match_game_md_section_8():
    assert tables.PAPER_FRACTION["gnn"][10] == 0.63
    assert tables.PAPER_FRACTION["expert"][20] is None
    assert tables.PAPER_FRACTION["mlp"][100] == 0.16
    # the derived rows are gnn / the printed comparative accuracy
    for other in ("greedy", "random", "mlp"):
        for n, ratio in tables.PAPER_COMPARATIVE[other].items():
            derived = tables.PAPER_FRACTION["gnn"][n] / ratio
            assert derived == pytest.approx(tables.PAPER_FRACTION[other][n], abs=0.011)


def test_the_registry_says_which_policy_fills_each_of_the_papers_rows():
    from perimeter_defense.policies.registry import paper_method, paper_policy, stands_in_for

    assert paper_policy("gnn", ["gnn", "greedy"]) == "gnn"  # the project's, in its place
    assert paper_policy("gnn", ["gnn", "gnn-paper"]) == "gnn-paper"  # the paper's own first
    assert paper_policy("mlp", ["greedy"]) == "mlp"  # neither played: what reproduce plays
    assert paper_policy("greedy", []) == "greedy"
    assert paper_method("gnn-paper") == "gnn" and paper_method("gnn") is None
    assert paper_method("greedy+negotiate") is None and paper_method("moon") is None
    assert stands_in_for("gnn") == "gnn" and stands_in_for("gnn-sampled") is None
    with pytest.raises(PerimeterDefenseError, match="paper's 'moon'"):
        paper_policy("moon", [])
