"""``reproduce`` at toy size: every section, every figure, and claims decided by numbers."""

from __future__ import annotations

import json

import pytest

from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments import claims as claims_module
from perimeter_defense.experiments import report

FIGURES = (
    "fig5_fraction_by_team_size",
    "fig6_top_views",
    "fig7_endgames",
    "fig8_sample_efficiency",
    "fig9_fraction_by_radius",
    "fig10_fraction_by_sensed",
)


@pytest.mark.slow
def test_reproduce_quick_at_toy_size_writes_every_section(tmp_path):
    out = tmp_path / "report"
    assert (
        main(
            [
                "reproduce",
                "--quick",
                "--sizes",
                "2,4",
                "--trials",
                "1",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    text = (out / "REPORT.md").read_text()
    for section in ("## Claims", "## Tables", "## Figures", "## Run"):
        assert section in text
    assert "Accuracy for small scales" in text and "Fraction of intruders caught" in text
    for name in FIGURES:
        assert (out / "figures" / f"{name}.png").stat().st_size > 0
        assert f"figures/{name}.png" in text
    claims = json.loads((out / "claims.json").read_text())
    assert len(claims) == 8
    assert {c["status"] for c in claims} <= {"holds", "does not hold", "not checked"}
    for claim in claims:
        assert f"| {claim['text']} | **{claim['status']}** |" in text
    assert (out / "tables.md").exists() and (out / "tables.csv").exists()


def _main_rows(fractions: dict[str, dict[int, float]], trials: int = 2):
    rows = []
    for policy, by_n in fractions.items():
        for n, f in by_n.items():
            for seed in range(trials):
                rows.append(
                    {
                        "policy": policy,
                        "team_size": n,
                        "n_intruders": n,
                        "seed": seed,
                        "captures": round(f * n),
                    }
                )
    return rows


def test_claims_are_decided_by_the_numbers():
    fractions = {
        "expert": {10: 0.6, 20: 0.9, 60: 0.9},
        "gnn": {10: 0.5, 20: 0.5, 60: 0.5},
        "greedy": {10: 0.4, 20: 0.3, 60: 0.3},
        "random": {10: 0.3, 20: 0.3, 60: 0.3},
        "mlp": {10: 0.4, 20: 0.3, 60: 0.2},
    }
    demos = [
        {
            "policy": "gnn",
            "team_size": 10,
            "n_intruders": 10,
            "seed": 0,
            "captures": c,
            "demonstrations": d,
        }
        for d, c in ((100, 3), (1000, 5))
    ]
    radius = [
        {"policy": "gnn", "team_size": 40, "n_intruders": 40, "seed": 0, "captures": c, "radius": r}
        for r, c in ((2.0, 20), (16.0, 1))
    ]
    sensed = [
        {
            "policy": "gnn",
            "team_size": 10,
            "n_intruders": 10,
            "seed": 0,
            "captures": c,
            "n_intruder_features": k,
        }
        for k, c in ((1, 6), (10, 4))
    ]
    claims = claims_module.check_claims(
        {
            "main": _main_rows(fractions),
            "demonstrations": demos,
            "radius": radius,
            "sensed": sensed,
        },
        {},
        (1000, 0.5, 900),
    )
    assert claims[0].status == "holds"  # 0.83 of the expert at N = 10
    assert "10: 0.83" in claims[0].evidence
    assert claims[1].status == "holds"  # 1.25, 1.67, 1.25, ... all above 1
    assert claims[2].status == "holds"  # flat at 0.5
    assert claims[3].status == "holds" and "mlp 0.20 vs random 0.30" in claims[3].evidence
    assert claims[4].status == "holds"
    assert claims[5].status == "holds"
    assert claims[6].status == "does not hold"
    assert claims[7].status == "holds" and "N = 1000" in claims[7].evidence


def test_claims_that_need_a_missing_policy_are_not_checked():
    rows = _main_rows({"expert": {4: 1.0}, "greedy": {4: 0.5}})
    claims = claims_module.check_claims({"main": rows}, {"gnn": "no shipped checkpoint"})
    assert claims[0].status == "not checked" and "gnn not available" in claims[0].evidence
    assert all(c.status == "not checked" for c in claims)


def test_full_mode_names_the_missing_library():
    with pytest.raises(PerimeterDefenseError, match="perimeter_defense.nonexistent"):
        report._import_library("perimeter_defense.nonexistent", ("generate",))
    with pytest.raises(PerimeterDefenseError, match="lacks no_such_function"):
        report._import_library("perimeter_defense.io", ("no_such_function",))


def test_sized_config_keeps_every_sweep_within_the_given_sizes():
    cfg = report.sized_config("quick", sizes=(2, 4, 6), trials=2)
    assert cfg.snapshot_sizes == (2, 4, 6) and cfg.endgame_size == 6
    assert cfg.radius_team_size == 6 and cfg.study_sizes == (2, 4, 6)
    assert cfg.study_trials == 2 and cfg.radius_trials == 2
    paper = report.sized_config("full")
    assert paper.sizes == (2, 4, 6, 8, 10, 20, 40, 60, 80, 100)
    assert paper.large == ((200, 10), (500, 5), (1000, 3))
    assert "expert" in paper.large_policies and "gnn+negotiate" in paper.large_policies
    assert paper.trials == 10
    assert paper.snapshot_sizes == (6, 20, 100) and paper.radius_team_size == 40
    with pytest.raises(PerimeterDefenseError, match="mode"):
        report.ReproduceConfig(mode="slow")


def test_too_few_games_decide_nothing():
    """One noisy game per size: every interval straddles its threshold."""
    rows = []
    for seed, (g, x) in enumerate([(3, 4), (5, 4)]):  # gnn 0.3 then 0.5, expert 0.4 twice
        for policy, c in (("gnn", g), ("expert", x)):
            rows.append(
                {"policy": policy, "team_size": 10, "n_intruders": 10, "seed": seed, "captures": c}
            )
    claims = claims_module.check_claims({"main": rows}, {}, (50, 0.01, 50))
    assert claims[0].status == "not checked" and "[" in claims[0].evidence
    assert claims[-1].status == "not checked" and "needs N = 1000" in claims[-1].evidence


def test_claims_are_decided_on_the_papers_method_when_played():
    fractions = {"expert": {4: 0.6}, "gnn-paper": {4: 0.3}, "gnn": {4: 0.6}}
    claims = claims_module.check_claims({"main": _main_rows(fractions)}, {})
    assert claims[0].text.startswith("gnn-paper") and claims[0].status == "does not hold"
    assert "gnn shown beside" in claims[0].evidence
