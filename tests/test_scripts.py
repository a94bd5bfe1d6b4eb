"""Every script of ``scripts/`` runs end to end at a tiny size and writes what it promises."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


def _run(monkeypatch, name: str, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", [str(SCRIPTS / name), *args])
    runpy.run_path(str(SCRIPTS / name), run_name="__main__")


def test_every_script_has_a_smoke_test():
    tested = {
        "ablations.py",
        "candidate_rank_study.py",
        "check_install_plan.py",
        "decision_rate_study.py",
        "docs_figures.py",
        "duplicate_pursuit_study.py",
        "information_ceiling.py",
        "large_game.py",
        "local_reference_study.py",  # its smoke test: tests/test_local_matching.py
        "paper_units_study.py",
        "scale_study.py",
        "urgent_threats_study.py",
        "preset_study.py",
        "quadrotor_study.py",
        "scaling_search.py",
    }
    assert {p.name for p in SCRIPTS.glob("*.py")} == tested


def test_docs_figures_draws_figure_5_from_the_kept_rows(monkeypatch, tmp_path, capsys):
    _run(
        monkeypatch,
        "docs_figures.py",
        "--results",
        str(ROOT / "docs/results"),
        "--out",
        str(tmp_path),
    )
    with Image.open(tmp_path / "fig5_fraction_by_team_size.png") as image:
        assert image.format == "PNG"
    assert "wrote" in capsys.readouterr().out


@pytest.mark.slow
def test_preset_study_at_one_game_per_size(monkeypatch, tmp_path):
    out, figure = tmp_path / "study.json", tmp_path / "study.png"
    _run(
        monkeypatch,
        "preset_study.py",
        "--games",
        "1",
        "--only",
        "default",
        "--out",
        str(out),
        "--figure",
        str(figure),
    )
    result = json.loads(out.read_text())
    assert "default" in json.dumps(result)
    with Image.open(figure) as image:
        assert image.format == "PNG"


@pytest.mark.slow
def test_ablations_at_a_tiny_size(monkeypatch, tmp_path):
    _run(
        monkeypatch,
        "ablations.py",
        "--out",
        str(tmp_path),
        "--trials",
        "1",
        "--sizes",
        "2",
        "--samples",
        "30",
        "--epochs",
        "1",
    )
    rows = json.loads((tmp_path / "ablations.json").read_text())
    assert [r["variant"] for r in rows][0] == "shipped recipe"
    assert all(0 <= r["fraction_caught"]["2"] <= 1 for r in rows)
    assert "| shipped recipe |" in (tmp_path / "ablations.md").read_text()


@pytest.mark.slow
def test_quadrotor_study_quick_with_one_trial(monkeypatch, tmp_path):
    pytest.importorskip("rotorpy", reason="the quadrotor study needs the robot extra")
    _run(monkeypatch, "quadrotor_study.py", "--quick", "--trials", "1", "--out", str(tmp_path))
    for name in ("quadrotor.json", "quadrotor.md", "quadrotor.png"):
        assert (tmp_path / name).exists()


def test_decision_rate_study_pairs_schedules_on_the_same_games(monkeypatch, tmp_path, capsys):
    out = tmp_path / "rate.json"
    _run(
        monkeypatch,
        "decision_rate_study.py",
        "--sizes",
        "4:2",
        "--schedules",
        "gnn r1,gnn r10 d10",
        "--out",
        str(out),
    )
    result = json.loads(out.read_text())
    assert {s["schedule"] for s in result["summary"]} == {"gnn r1", "gnn r10 d10"}
    base = next(s for s in result["summary"] if s["schedule"] == "gnn r1")
    assert base["paired_difference"] == 0 and base["games"] == 2
    assert "vs gnn r1" in capsys.readouterr().out


def test_duplicate_pursuit_study_measures_and_draws(monkeypatch, tmp_path):
    out, fig = tmp_path / "dup.json", tmp_path / "dup.png"
    _run(
        monkeypatch,
        "duplicate_pursuit_study.py",
        "--sizes",
        "4:1,6:1",
        "--policies",
        "expert=expert",
        "greedy=greedy",
        "--json",
        str(out),
        "--figure",
        str(fig),
    )
    rows = json.loads(out.read_text())["rows"]
    assert {(r["label"], r["team_size"]) for r in rows} == {
        (p, n) for p in ("expert", "greedy") for n in (4, 6)
    }
    assert all(r["duplicate_fraction"] == 0 for r in rows if r["label"] == "expert")
    with Image.open(fig) as image:
        assert image.format == "PNG"


def test_paper_units_study_pairs_both_units_on_the_same_games(monkeypatch, tmp_path, capsys):
    out = tmp_path / "units.json"
    _run(
        monkeypatch,
        "paper_units_study.py",
        "--sizes",
        "10:1",
        "--presets",
        "default",
        "--out",
        str(out),
    )
    rows = json.loads(out.read_text())["rows"]
    by = {r["variant"]: r["captures"] for r in rows}
    # at N = 10 (R = 1) the two units are the same inputs: the same games
    assert by["gnn-paper (metres)"] == by["gnn-paper (over R)"]
    assert "| default | 10 | 1 | gnn-paper (metres)" in capsys.readouterr().out


def test_scale_study_runs_evaluate_per_variant_and_tabulates(monkeypatch, tmp_path, capsys):
    out = tmp_path / "scale.json"
    _run(
        monkeypatch,
        "scale_study.py",
        "--sizes",
        "4:2",
        "--out",
        str(tmp_path / "runs"),
        "--variants",
        "expert=expert",
        "random=random",
        "greedy=greedy",
        "--reference",
        "random",
        "--json",
        str(out),
    )
    rows = json.loads(out.read_text())["rows"]
    assert [r["variant"] for r in rows] == ["expert", "random", "greedy"]
    assert rows[0]["over_expert"] == 1 and rows[0]["gap_closed"] == 1
    assert "| greedy | 4 | 2 |" in capsys.readouterr().out


def test_information_ceiling_scores_every_level_on_a_held_out_game(monkeypatch, tmp_path, capsys):
    from dataclasses import replace

    from perimeter_defense.learn.dagger import run_dagger
    from perimeter_defense.learn.dagger_config import DaggerConfig

    config = replace(
        DaggerConfig(),
        rounds=0,
        sizes=((6, 2, 30),),
        epochs=1,
        hidden=8,
        message=4,
        expert_sees="heading",
        wide_view=True,
    )
    run_dagger(config, tmp_path / "run", log=None)
    out = tmp_path / "ceiling.json"
    _run(
        monkeypatch,
        "information_ceiling.py",
        "--run",
        str(tmp_path / "run"),
        "--sizes",
        "6",
        "--epochs",
        "1",
        "--json",
        str(out),
    )
    rows = json.loads(out.read_text())["rows"]
    assert [r["level"] for r in rows] == [
        "candidates",
        "wide",
        "wide+messages",
        "wide+defenders",
        "oracle",
    ]
    assert all(0 <= r["accuracy"] <= 1 for r in rows)
    assert "| oracle |" in capsys.readouterr().out


def test_install_plan_check_refuses_a_plan_that_replaces_torch(monkeypatch, capsys):
    # the resolver itself runs in make test-rl-latest (it needs the package index)
    import importlib.util

    spec = importlib.util.spec_from_file_location("plan", SCRIPTS / "check_install_plan.py")
    plan = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plan)
    clean = [("benchmarl", "1.5.2"), ("torchvision", "0.28.0")]
    for extra, code in (([], 0), ([("torch", "2.14.1"), ("nvidia-nccl-cu13", "2.30.7")], 1)):
        monkeypatch.setattr(plan, "planned", lambda *_, e=extra: clean + e)
        assert plan.main(["benchmarl", "torch==2.13.0"]) == code
    assert "nvidia-nccl-cu13 2.30.7" in capsys.readouterr().out
    assert plan.main([]) == 2


def test_candidate_rank_study_ranks_the_expert_target_by_each_ordering(monkeypatch, capsys):
    _run(monkeypatch, "candidate_rank_study.py", "--sizes", "12", "--steps", "0", "5")
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 12 |")]
    assert len(rows) == 6 and {r.split(" | ")[2] for r in rows} == {
        "distance",
        "azimuth arc",
        "breaching arc",
    }


def test_urgent_threats_study_plays_each_policy_on_the_same_game(monkeypatch, capsys):
    _run(
        monkeypatch,
        "urgent_threats_study.py",
        *("--size", "8", "--steps", "60", "--urgent", "3"),
        *("--policy", "random", "--policy", "greedy"),
    )
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert rows[0].startswith("| policy | intruded |") and len(rows) == 3  # header, 2 policies


def test_large_game_plays_one_whole_game_and_writes_its_totals(monkeypatch, capsys, tmp_path):
    out = tmp_path / "game.json"
    _run(
        monkeypatch,
        "large_game.py",
        *("--policy", "greedy", "--size", "6", "--every", "50", "--json", str(out)),
    )
    data = json.loads(out.read_text())
    assert data["captures"] + data["intrusions"] + data["intruders_left"] == 6
    assert data["progress"] and "whole game: policy greedy" in capsys.readouterr().out


def test_scaling_search_at_one_game_per_size(monkeypatch, tmp_path, capsys):
    out = tmp_path / "search.json"
    args = ["--games", "1", "--sizes", "2", "20", "--only", "calibrated", "ring 2 m wide"]
    _run(
        monkeypatch, "scaling_search.py", *args, "--policies", "random", "expert", "--out", str(out)
    )
    data = json.loads(out.read_text())
    assert set(data) == {"calibrated", "ring 2 m wide"}
    ring = data["ring 2 m wide"]
    assert set(ring["random"]) == {"2", "20"} and set(ring["expert"]) == {"2"}  # paper: N <= 10
    assert ring["options"]["20"]["annulus_outer"] == pytest.approx(1 + 2 / 2**0.5)
    assert ring["random_mae"] is not None and "MAE" in capsys.readouterr().out
    search = runpy.run_path(str(SCRIPTS / "scaling_search.py"))
    grow = search["SETTINGS"]["ring 2 R^0.5 wide past N = 10"]
    assert grow(10)["annulus_outer"] == pytest.approx(3.0)  # the preset's ring up to N = 10
    assert grow(4)["annulus_outer"] == pytest.approx(3.0)
    assert grow(160)["annulus_outer"] == pytest.approx(1 + 2 * 2 / 4)  # R = 4: 4 m wide
