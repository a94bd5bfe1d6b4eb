"""The command line end to end: summaries, JSON, scenario files, and clean errors."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perimeter_defense import sample_scenario, save_scenario
from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_prints_a_summary(capsys):
    code, out, _ = run(capsys, "simulate", "--team-size", "6", "--seed", "2")
    assert code == 0
    assert "captures" in out and "intrusions" in out and "6 defenders vs 6 intruders" in out


def test_simulate_json_sums_over_games(capsys):
    code, out, _ = run(
        capsys,
        "simulate",
        "--policy",
        "greedy",
        "--defenders",
        "5",
        "--intruders",
        "4",
        "--games",
        "3",
        "--json",
    )
    assert code == 0
    data = json.loads(out)
    for key in ("captures", "intrusions", "unresolved", "steps", "time"):
        assert key in data
    assert len(data["games"]) == 3
    assert data["captures"] == sum(g["captures"] for g in data["games"])
    assert data["captures"] + data["intrusions"] + data["unresolved"] == 12


def test_simulate_same_seed_same_answer(capsys):
    outs = [
        run(capsys, "simulate", "--policy", "random", "--team-size", "8", "--seed", "5", "--json")[
            1
        ]
        for _ in range(2)
    ]
    assert json.loads(outs[0]) == json.loads(outs[1])


def test_scenario_file_round_trip(capsys, tmp_path):
    path = tmp_path / "scene.json"
    code, out, _ = run(
        capsys,
        "simulate",
        "--team-size",
        "5",
        "--seed",
        "9",
        "--json",
        "--save-scenario",
        str(path),
    )
    assert code == 0 and path.exists()
    code, again, _ = run(capsys, "simulate", "--scenario", str(path), "--seed", "9", "--json")
    assert code == 0
    assert json.loads(again)["captures"] == json.loads(out)["captures"]


def test_scenario_file_overrides_game_settings(capsys, tmp_path):
    s = sample_scenario(3, seed=0)
    s.overrides["dt"] = 0.005
    path = tmp_path / "s.json"
    save_scenario(s, path)
    code, out, _ = run(capsys, "simulate", "--scenario", str(path), "--json")
    data = json.loads(out)
    assert code == 0
    assert data["time"] == pytest.approx(data["steps"] * 0.005)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--policy", "nope"], "unknown policy 'nope'"),
        (["simulate", "--intruder-strategy", "sneaky"], "sneaky"),
        (["simulate", "--dt", "0.5"], "--dt 0.5"),
        (["simulate", "--dt", "nan"], "nan"),
        (["simulate", "--team-size", "-3"], "-3"),
        (["simulate", "--games", "0"], "'0'"),
        (["simulate", "--scenario", "/does/not/exist.json"], "does not exist"),
        (["simulate", "--scenario-family", "donut"], "donut"),
        (["simulate", "--render", "out.jpg"], "out.jpg"),
        (["simulate", "--team-size", "3", "--defenders", "2"], "either"),
        (["simulate", "--capture-radius", "-1"], "--capture-radius"),
        (["simulate", "--bogus"], "--bogus"),
    ],
)
def test_bad_input_gives_one_line_and_exit_code_2(capsys, argv, needle):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors exit directly
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2
    lines = [line for line in err.strip().splitlines() if line]
    assert lines and needle in lines[-1]
    assert "Traceback" not in err


def test_malformed_scenario_file(capsys, tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"radius": 1, "defenders": [[0, 0.1]], "intruders": [[2, 0]')
    code, _, err = run(capsys, "simulate", "--scenario", str(path))
    assert code == 2 and "not valid JSON" in err and len(err.strip().splitlines()) == 1


def test_intruder_inside_the_dome_in_a_file(capsys, tmp_path):
    path = tmp_path / "inside.json"
    path.write_text(json.dumps({"radius": 1.0, "defenders": [[0, 0.1]], "intruders": [[0.2, 0.1]]}))
    code, _, err = run(capsys, "simulate", "--scenario", str(path))
    assert code == 2 and "not outside the dome" in err


def test_console_script_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "perimeter_defense.cli", "simulate", "--team-size", "3", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["defenders"] == 3
    bad = subprocess.run(
        [sys.executable, "-m", "perimeter_defense.cli", "simulate", "--policy", "zzz"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert np.size(bad.stderr.strip().splitlines()) == 1


def test_a_closed_pipe_ends_quietly():
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line, as after `| head -0`
    proc = subprocess.run(
        [sys.executable, "-m", "perimeter_defense.console", "simulate", "--team-size", "2"],
        stdout=write,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
    )
    os.close(write)
    assert proc.returncode == 141 and proc.stderr == ""


def test_a_misspelled_option_gets_the_closest_one(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["simulate", "--teamsize", "10"])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert "did you mean --team-size?" in err and err.count("\n") == 1


def test_a_too_long_horizon_names_the_step_count_and_the_option(capsys):
    code, _, err = run(capsys, "simulate", "--t-max", "20000.01")
    assert code == 2
    assert "would take 2,000,001 steps, over the limit of 2,000,000" in err
    assert "lower --t-max to at most 20000 s" in err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--games", "1000000000"], "exceeds the limit of 10,000 (--games)"),
        (["--games", "5000", "--team-size", "1000"], "over the limit of 2,000,000"),
    ],
)
def test_runs_too_big_to_hold_are_refused_with_the_reason(capsys, argv, needle):
    code, _, err = run(capsys, "simulate", *argv)
    assert code == 2 and needle in err and err.count("\n") == 1


def test_a_long_run_is_announced_before_it_starts(capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise PerimeterDefenseError("stop before playing")

    monkeypatch.setattr("perimeter_defense.policies.rollout.play", refuse)
    code, _, err = run(capsys, "simulate", "--policy", "greedy", "--t-max", "19000")
    assert code == 2
    first = err.splitlines()[0]
    assert "up to 1,900,000 steps" in first and " h and " in first and "memory" in first


def test_a_huge_trajectory_is_announced_with_its_size(capsys, monkeypatch, tmp_path):
    def refuse(*args, **kwargs):
        raise PerimeterDefenseError("stop before playing")

    monkeypatch.setattr("perimeter_defense.experiments.recording.play_recorded", refuse)
    target = tmp_path / "t.npz"
    code, _, err = run(capsys, "simulate", "--t-max", "19999", "--trajectory", str(target))
    assert code == 2 and "a trajectory of 1.66 GB before compression" in err.splitlines()[0]
    assert not target.exists()


def test_the_summary_and_json_record_the_rules(capsys):
    code, out, _ = run(capsys, "simulate", "--team-size", "2", "--games", "2", "--negotiate",
                       "--policy", "greedy", "--json")  # fmt: skip
    data = json.loads(out)
    assert data["preset"] == "default" and data["negotiate"] is True
    assert data["dynamics"] == "point" and data["seeds"] == [0, 1]
    assert data["rules"]["dt"] == 0.01 and data["rules"]["intruder_strategy"] == "matched"
    code, out, _ = run(capsys, "simulate", "--team-size", "2", "--seed", "4")
    assert "rules: preset default, negotiate off, point defenders" in out and "seed 4" in out


@pytest.fixture
def replay_file(tmp_path):
    path = tmp_path / "game.npz"
    assert main(["simulate", "--team-size", "2", "--trajectory", str(path)]) == 0
    return path


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--policy", "gnn"], "--policy"),
        (["--team-size", "4"], "--team-size"),
        (["--games", "3"], "--games"),
        (["--negotiate"], "--negotiate"),
        (["--dt", "0.005", "--seed", "3"], "--dt, --seed"),
    ],
)
def test_replay_refuses_the_options_it_cannot_honour(capsys, replay_file, extra, named):
    capsys.readouterr()
    code, _, err = run(capsys, "simulate", "--replay", str(replay_file), *extra)
    assert code == 2 and f"cannot honour {named}" in err and err.count("\n") == 1


def test_replay_draws_with_the_options_it_honours(capsys, replay_file, tmp_path):
    capsys.readouterr()
    code, out, _ = run(capsys, "simulate", "--replay", str(replay_file), "--json")
    assert code == 0 and json.loads(out)["defenders"] == 2


def test_a_full_disk_names_the_file(capsys, tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    monkeypatch.chdir(tmp_path)  # a short name: a long one is shortened in the message
    code, _, err = run(capsys, "simulate", "--team-size", "2", "--trajectory", "game.npz")
    assert code == 2 and "'game.npz': No space left on device" in err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--trials", "1000000000"], "--trials 1,000,000,000 exceeds the limit of 100,000"),
        (["--trials", "100000", "--sizes", "2,3,4,5,6,7,8,9,10,11"], "over the limit of 1,000,000"),
        (["--sizes", "30000"], "--sizes 30,000 exceeds the limit of 20,000"),
    ],
)
def test_sweeps_too_big_are_refused_before_any_work(capsys, tmp_path, argv, needle):
    out = tmp_path / "run"
    code, _, err = run(capsys, "evaluate", "--out", str(out), *argv)
    assert code == 2 and needle in err and err.count("\n") == 1
    assert not out.exists()


def test_a_long_sweep_is_announced(capsys, tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise PerimeterDefenseError("stop before playing")

    monkeypatch.setattr("perimeter_defense.experiments.evaluation.evaluate", refuse)
    argv = ["--policies", "expert", "--sizes", "400", "--trials", "50", "--workers", "2"]
    code, _, err = run(capsys, "evaluate", "--out", str(tmp_path / "run"), *argv)
    assert code == 2 and err.startswith("perimeter-defense: 50 games: about")


@pytest.mark.parametrize(
    "intruder, needle",
    [([1e300, 0.0], "beyond 1000 R"), ([3.0, float("nan")], "must be finite")],
)
def test_scenario_coordinates_are_finite_and_near_the_arena(capsys, tmp_path, intruder, needle):
    path = tmp_path / "s.json"
    data = {"radius": 1.0, "defenders": [[0.0, 0.5]], "intruders": [intruder]}
    path.write_text(json.dumps(data))
    code, _, err = run(capsys, "simulate", "--scenario", str(path))
    assert code == 2 and needle in err and err.count("\n") == 1


def test_a_corrupt_results_log_is_refused_before_the_estimate(capsys, tmp_path):
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "results.jsonl").write_text('{"key": "a", "row": {}}\nnot json\n{"key": "b"}\n')
    code = main(["evaluate", "--policies", "expert", "--sizes", "1000", "--trials", "50",
                 "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "corrupt at line 2" in err[0], err


def test_an_output_folder_that_is_a_fifo_is_named_as_such(capsys, tmp_path):
    import os

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    code = main(["evaluate", "--policies", "expert", "--sizes", "4", "--out", str(fifo)])
    err = capsys.readouterr().err
    assert code == 2 and "not a folder (a FIFO" in err, err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--animate", "{out}/a.gif", "--fps", "1000000000"], "[1, 240]"),
        (["simulate", "--fps", "241"], "[1, 240]"),
        (["simulate", "--render", "{out}/x.png", "--render-3d", "{out}/x.png"], "both write"),
        (["simulate", "--render", "{out}/x.png", "--render-3d", "{out}/./x.png"], "both write"),
        (["evaluate", "--out", "{out}/r", "--workers", "1000000000"], "at most 1,024 worker"),
        (["generate", "--out", "{out}/d", "--samples", "4", "--workers", "2000"], "at most 1,024"),
        (
            ["evaluate", "--out", "{out}/r", "--policies", "gnn", "--sizes", "4", "--trials", "1",
             "--checkpoint", "gnn=a.pt", "--checkpoint", "gnn=b.pt"],
            "--checkpoint names 'gnn' twice ('a.pt' and 'b.pt')",
        ),
        (["simulate", "--config", "{out}/twice.json"], "'seed' is given twice"),
    ],
)  # fmt: skip
def test_values_that_would_be_taken_in_silence_are_refused(capsys, tmp_path, argv, needle):
    """A frame rate no GIF can hold, two outputs that are one file, a billion workers, a
    policy given two checkpoints, a config key given twice: one line and exit code 2, before
    any game is played or file written."""
    (tmp_path / "twice.json").write_text('{"seed": 1, "team-size": 3, "seed": 2}')
    argv = [a.replace("{out}", str(tmp_path)) for a in argv]
    try:
        code, _, err = run(capsys, *argv)
    except SystemExit as exc:  # argument types refuse from inside the parser
        code, err = exc.code, capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["twice.json"]


# ----------------------------------------------------------------------------------------
# output folders: another run's results are replaced only with --overwrite


def _contents(folder):
    """Every file below ``folder`` and its bytes (lock files aside)."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.endswith(".lock")
    }


def _refused(capsys, argv, folder, holds):
    """``argv`` ends with one line on stderr naming ``folder`` and what it ``holds``, and
    leaves every file of the folder as it was."""
    before = _contents(folder)
    code, _, err = run(capsys, *argv)
    assert code == 2 and err.count("\n") == 1, err
    assert f"'{folder}' holds {holds}" in err and "--overwrite to replace it" in err, err
    assert _contents(folder) == before


SWEEP = ["--sizes", "2", "--trials", "1", "--workers", "1", "--no-progress"]


@pytest.mark.parametrize("foreign", ["another-sweep", "only-a-results-csv"])
def test_evaluate_refuses_another_sweeps_folder_unless_asked_to_overwrite(
    capsys, tmp_path, foreign
):
    out = tmp_path / "sweep"
    if foreign == "another-sweep":
        assert main(["evaluate", "--out", str(out), "--policies", "greedy", *SWEEP]) == 0
        holds = "config.json, results.csv, results.json, results.jsonl of a sweep with other"
    else:
        out.mkdir()
        (out / "results.csv").write_text("policy,team_size\nmine,3\n")
        holds = "results.csv without the config.json"
    capsys.readouterr()
    argv = ["evaluate", "--out", str(out), "--policies", "random", *SWEEP]
    _refused(capsys, argv, out, holds)
    code, out_text, _ = run(capsys, *argv, "--overwrite")
    assert code == 0 and "1 played now" in out_text
    logged = (out / "results.jsonl").read_text().splitlines()
    assert len(logged) == 1 and '"policy": "random"' in logged[0]  # the old sweep's rows went
    assert [r["policy"] for r in json.loads((out / "results.json").read_text())] == ["random"]
    code, out_text, _ = run(capsys, *argv)  # the same settings resume
    assert code == 0 and "0 played now, 1 from the log" in out_text


def test_generate_replaces_a_part_of_other_settings_only_with_overwrite(capsys, tmp_path):
    data = tmp_path / "data"
    argv = ["generate", "--team-size", "3", "--shard-size", "20", "--out", str(data)]
    argv += ["--workers", "1", "--no-progress"]
    assert main([*argv, "--samples", "40"]) == 0
    capsys.readouterr()
    _refused(capsys, [*argv, "--samples", "60"], data, "part 'initial-n3' made with other settings")
    assert main([*argv, "--samples", "60", "--overwrite"]) == 0
    manifest = json.loads((data / "manifest.json").read_text())
    assert manifest["parts"]["initial-n3"]["config"]["samples"] == 60
    assert len(list(data.glob("initial-n3-*.npz"))) == 3


def _dagger_argv(out, *more):
    return ["dagger", "--out", str(out), "--rounds", "0", "--sizes", "3:1", "--epochs", "1", *more]


def test_dagger_refuses_to_export_onto_a_file_of_its_own_run(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (tmp_path / "alias").symlink_to(out)
    for export in (out / "model-round0.pt", tmp_path / "alias" / "model-round0.pt"):
        code, _, err = run(capsys, *_dagger_argv(out, "--export", str(export)))
        assert code == 2 and err.count("\n") == 1, err
        assert "is model-round0.pt of the run folder" in err and "which the run writes" in err
    assert list(out.iterdir()) == []


def _dagger_record(tmp_path, **recipe):
    from perimeter_defense.cli import build_parser
    from perimeter_defense.cli.dagger import dagger_config
    from perimeter_defense.learn.dagger import RUN_FORMAT

    args = build_parser().parse_args(_dagger_argv(tmp_path))
    return {"format": RUN_FORMAT, "dagger_config": {**dagger_config(args).to_json(), **recipe}}


def test_dagger_refuses_another_runs_folder_and_overwrite_clears_it_first(
    capsys, tmp_path, monkeypatch
):
    other = tmp_path / "other-recipe"
    other.mkdir()
    (other / "config.json").write_text(json.dumps(_dagger_record(tmp_path, epochs=7)))
    for name in ("data-round0.npz", "model-round4.pt", "log.txt"):
        (other / name).write_bytes(b"old")
    dataset = tmp_path / "dataset"
    dataset.mkdir()
    (dataset / "manifest.json").write_text('{"format": "a dataset"}')
    _refused(capsys, _dagger_argv(other), other, "config.json, data-round0.npz, log.txt")
    _refused(capsys, _dagger_argv(dataset), dataset, "manifest.json without the config.json")
    seen = []

    def dagger(config, out, **_):
        seen.append(sorted(p.name for p in Path(out).iterdir()))
        return {"rounds": []}

    monkeypatch.setattr("perimeter_defense.learn.dagger.run_dagger", dagger)
    assert main(_dagger_argv(other, "--overwrite")) == 0
    assert seen == [[".dagger.lock"]]  # the other recipe's files went before the run started


def test_reproduce_refuses_another_configurations_report(capsys, tmp_path, monkeypatch):
    from dataclasses import asdict

    from perimeter_defense.experiments import report

    out = tmp_path / "report"
    out.mkdir()
    ours = asdict(report.sized_config("quick", sizes=[2], trials=1))
    (out / "reproduce.json").write_text(json.dumps({"config": {**ours, "trials": 5}}))
    (out / "REPORT.md").write_text("the other report")
    argv = ["reproduce", "--quick", "--sizes", "2", "--trials", "1", "--out", str(out)]
    _refused(capsys, argv, out, "REPORT.md, reproduce.json of a reproduction with other settings")

    def stop(run):
        raise PerimeterDefenseError("stopped after the folder was claimed")

    monkeypatch.setattr(report, "_availability", stop)
    code, _, err = run(capsys, *argv, "--overwrite")
    assert code == 2 and "stopped after the folder was claimed" in err
    assert not (out / "REPORT.md").exists()
    record = json.loads((out / "reproduce.json").read_text())
    assert record == json.loads(json.dumps({"config": ours}))
    code, _, err = run(capsys, *argv)  # the same settings, cut short before: resumed
    assert code == 2 and "stopped after the folder was claimed" in err
