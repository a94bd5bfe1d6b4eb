"""Sweeps: seeded cells, backends that agree, resumable logs, and the re-planning default."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from perimeter_defense import backends
from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments import evaluation as ev
from perimeter_defense.experiments import results
from perimeter_defense.policies.registry import policy_spec
from perimeter_defense.sim.scenarios import sample_scenario

SMALL = ev.EvaluationConfig.make(
    policies=("expert", "greedy", "random"), sizes=(2, 5), trials=2, seed=3
)


def _comparable(rows):
    return [results.comparable(r) for r in rows]


def test_cells_pair_every_policy_on_the_same_seeded_scenarios():
    cells = ev.make_cells(SMALL)
    assert len(cells) == 3 * 2 * 2
    for cell in cells:
        assert cell.seed == SMALL.seed + cell.trial
    by_policy = {p: [(c.team_size, c.seed) for c in cells if c.policy == p] for p in SMALL.policies}
    assert len({tuple(v) for v in by_policy.values()}) == 1
    assert {c.rules.game.replan_every for c in cells if c.policy == "expert"} == {
        policy_spec("expert").replan_every
    }
    assert {c.rules.game.replan_every for c in cells if c.policy == "random"} == {1}
    assert len({c.key for c in cells}) == len(cells)


def test_run_cell_plays_the_seeded_scenario_and_is_reproducible():
    cell = ev.Cell.make("greedy", 4, 7)
    a, b = ev.run_cell(cell), ev.run_cell(cell)
    assert results.comparable(a) == results.comparable(b)
    assert a["captures"] + a["intrusions"] + a["unresolved"] == 4
    assert a["radius"] == pytest.approx(sample_scenario(4, seed=7).radius)
    assert set(results.ROW_FIELDS) <= set(a)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"policies": ("expert", "nope")}, "nope"),
        ({"sizes": (2, 0)}, "team sizes"),
        ({"sizes": (2, 2)}, "repeat"),
        ({"trials": 0}, "trials"),
        ({"intruder_strategy": "sneaky"}, "sneaky"),
        ({"scenario": "moon"}, "moon"),
    ],
)
def test_bad_configurations_fail_before_any_game(tmp_path, kwargs, match):
    with pytest.raises(PerimeterDefenseError, match=match):
        config = ev.EvaluationConfig.make(**{"policies": ("expert",), "sizes": (2,), **kwargs})
        ev.evaluate(config, tmp_path / "out", workers=1, progress=False)
    assert not (tmp_path / "out").exists()


def test_cli_rejects_unknown_policies_and_bad_sizes(tmp_path, capsys):
    assert main(["evaluate", "--policies", "expert,bogus", "--out", str(tmp_path / "a")]) == 2
    assert "bogus" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--sizes", "2,-1", "--out", str(tmp_path / "b")])
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_evaluate_writes_tidy_results_and_the_resolved_configuration(tmp_path):
    result = ev.evaluate(SMALL, tmp_path, workers=2, progress=False)
    assert result.computed == 12
    json_rows = json.loads((tmp_path / "results.json").read_text())
    csv_rows = results.load_rows(tmp_path / "results.csv")
    assert _comparable(json_rows) == _comparable(result.rows) == _comparable(csv_rows)
    assert [(r["policy"], r["team_size"], r["trial"]) for r in result.rows] == [
        (c.policy, c.team_size, c.trial) for c in ev.make_cells(SMALL)
    ]
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["evaluation"]["replan_every"]["expert"] == policy_spec("expert").replan_every
    assert config["game"]["intruder_strategy"] == "matched"
    # serial in this process gives the same rows as the process pool
    serial = ev.evaluate(SMALL, None, workers=1, progress=False)
    assert _comparable(serial.rows) == _comparable(result.rows)


def test_a_changed_checkpoint_replays_its_games(tmp_path):
    import shutil

    from perimeter_defense.learn.learned import default_checkpoint

    model = tmp_path / "gnn.pt"
    shutil.copy(default_checkpoint("gnn"), model)
    config = ev.EvaluationConfig.make(
        policies=("gnn", "greedy"), sizes=(3,), trials=2, checkpoints={"gnn": str(model)}
    )
    out = tmp_path / "run"
    assert ev.evaluate(config, out, workers=1, progress=False).computed == 4
    assert ev.evaluate(config, out, workers=1, progress=False).computed == 0
    with open(model, "ab") as f:  # other bytes, same path; torch still loads the archive
        f.write(b"\0")
    again = ev.evaluate(config, out, workers=1, progress=False)
    assert again.computed == 2  # the gnn games only; greedy's rows are reused
    assert {r["policy"] for r in again.rows} == {"gnn", "greedy"}


def test_finished_cells_are_never_recomputed(tmp_path, monkeypatch):
    first = ev.evaluate(SMALL, tmp_path, workers=1, progress=False)
    calls = []
    monkeypatch.setattr(ev, "run_cell", lambda cell: calls.append(cell) or {})
    again = ev.evaluate(SMALL, tmp_path, workers=1, progress=False)
    assert calls == [] and again.computed == 0
    assert again.rows == first.rows


def test_a_torn_last_line_is_dropped_and_its_cell_replayed(tmp_path):
    ev.evaluate(SMALL, tmp_path, workers=1, progress=False)
    log = tmp_path / results.RESULTS_LOG
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    again = ev.evaluate(SMALL, tmp_path, workers=1, progress=False)
    assert again.computed == 1
    keys = [json.loads(line)["key"] for line in log.read_text().splitlines()]
    assert len(keys) == len(set(keys)) == 12


def test_a_corrupt_line_inside_the_log_is_an_error(tmp_path):
    log = tmp_path / results.RESULTS_LOG
    log.write_text('{"key": "a", "row": {}}\nnot json\n{"key": "b", "row": {}}\n')
    with pytest.raises(PerimeterDefenseError, match="line 2"):
        results.ResultsLog(log)


def _log_keys(path: Path) -> list[str]:
    return [json.loads(line)["key"] for line in path.read_text().splitlines() if line.strip()]


@pytest.mark.slow
def test_a_killed_evaluate_resumes_and_finishes_every_cell_exactly_once(tmp_path):
    out = tmp_path / "run"
    args = [
        sys.executable,
        "-m",
        "perimeter_defense.cli",
        "evaluate",
        "--policies",
        "expert,greedy,random",
        "--sizes",
        "2,4,8",
        "--trials",
        "2",
        "--seed",
        "5",
        "--workers",
        "2",
        "--no-progress",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    log = out / results.RESULTS_LOG
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and len(log.read_bytes().splitlines()) >= 3:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the command and its workers
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    partial = len(_log_keys(log))
    assert 0 < partial < 18
    assert subprocess.run(args, capture_output=True).returncode == 0
    keys = _log_keys(log)
    assert len(keys) == len(set(keys)) == 18
    resumed = results.load_rows(out / "results.json")
    config = ev.EvaluationConfig.make(
        policies=("expert", "greedy", "random"), sizes=(2, 4, 8), trials=2, seed=5
    )
    fresh = ev.evaluate(config, None, workers=1, progress=False)
    assert _comparable(resumed) == _comparable(fresh.rows)


def test_without_ray_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(PerimeterDefenseError, match=r'pip install "perimeter-defense\[ray\]"'):
        ev.evaluate(
            ev.EvaluationConfig.make(policies=("expert",), sizes=(2,), trials=1),
            None,
            backend="ray",
            progress=False,
        )


def test_address_needs_the_ray_backend():
    with pytest.raises(PerimeterDefenseError, match="--backend ray"):
        backends.execute(
            ev.run_cell,
            [ev.Cell.make("expert", 2, 0)],
            lambda k, r: None,
            address="ray://nowhere:1",
        )


@pytest.mark.slow
@pytest.mark.parametrize("policy, games", [("expert", 20), ("greedy", 5)])
def test_replanning_every_few_steps_gives_the_same_captures(policy, games):
    """Under equilibrium play a matched pair's payoff stays constant (paper section 3.5) and
    the game re-plans at every event, so the evaluation default agrees with re-planning at
    every step (measured: expert 20/20 and greedy 20/20 games identical at N = 10)."""
    k = policy_spec(policy).replan_every
    every = [
        ev.run_cell(ev.Cell.make(policy, 10, s, replan_every=1))["captures"] for s in range(games)
    ]
    sparse = [
        ev.run_cell(ev.Cell.make(policy, 10, s, replan_every=k))["captures"] for s in range(games)
    ]
    assert sparse == every


def test_a_second_sweep_into_the_same_folder_is_refused(tmp_path):
    """Two evaluate runs into one --out would play and log every game twice."""
    from perimeter_defense.io import exclusive_lock

    config = ev.EvaluationConfig(policies=("greedy",), sizes=(2,), trials=1)
    with exclusive_lock(tmp_path / ".evaluate.lock", "test"):
        with pytest.raises(PerimeterDefenseError, match="in use by another running command"):
            ev.evaluate(config, tmp_path, progress=False)
    assert not (tmp_path / "results.jsonl").exists()


def test_overwrite_replaces_another_sweep_and_its_log(tmp_path):
    first = ev.EvaluationConfig(policies=("greedy",), sizes=(2,), trials=2)
    second = ev.EvaluationConfig(policies=("greedy",), sizes=(2,), trials=1)
    ev.evaluate(first, tmp_path, workers=1, progress=False)
    with pytest.raises(PerimeterDefenseError, match=r"other settings \(evaluation.trials\)"):
        ev.evaluate(second, tmp_path, workers=1, progress=False)
    assert len(json.loads((tmp_path / "results.json").read_text())) == 2
    again = ev.evaluate(second, tmp_path, workers=1, progress=False, overwrite=True)
    assert again.computed == 1  # the log went with the other sweep: nothing is reused
    assert len((tmp_path / results.RESULTS_LOG).read_text().splitlines()) == 1
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["evaluation"]["trials"] == 1


def test_a_sweep_refused_by_the_lock_prints_no_estimate_first(tmp_path, capsys):
    """The folder another sweep writes into is named before the projected cost is."""
    from perimeter_defense.cli import main
    from perimeter_defense.io import exclusive_lock

    with exclusive_lock(tmp_path / ev.EVALUATE_LOCK, "test"):
        code = main(
            ["evaluate", "--policies", "expert", "--sizes", "1000", "--trials", "50"]
            + ["--out", str(tmp_path)]
        )
    err = capsys.readouterr().err
    assert code == 2 and "in use by another running command" in err
    assert "at most" not in err and len(err.strip().splitlines()) == 1
