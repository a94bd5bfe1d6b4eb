"""Trajectories: recorded from outside the game, saved, loaded back and drawn."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from perimeter_defense import plotting
from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments.recording import play_recorded
from perimeter_defense.policies.registry import make_policy
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED
from perimeter_defense.sim.scenarios import sample_scenario
from perimeter_defense.sim.trajectory import load_trajectory


@pytest.fixture(scope="module")
def recorded():
    scenario = sample_scenario(5, seed=1, games=3)
    result, trajectory = play_recorded(
        scenario, make_policy("expert"), games="all", meta={"policy": "expert"}
    )
    return scenario, result, trajectory


def test_recording_does_not_change_the_games(recorded):
    scenario, result, _ = recorded
    plain = play(scenario, make_policy("expert"))
    for name in ("captures", "intrusions", "steps", "outcome", "captured_by"):
        assert np.array_equal(getattr(plain, name), getattr(result, name)), name


def test_every_step_of_every_game_is_kept(recorded):
    _, result, t = recorded
    assert list(t.games) == [0, 1, 2]
    assert np.array_equal(t.length, result.steps + 1)
    for g in range(3):
        last = int(t.length[g]) - 1
        assert np.allclose(np.diff(t.time[g, : last + 1]), t.dt)
        assert t.time[g, last] == pytest.approx(result.time[g])
        assert np.allclose(t.intruders[g, last], result.intruders[g])
        assert np.allclose(t.defenders[g, last], result.defenders[g])
        # alive flags only ever switch off
        assert not (np.diff(t.intruder_alive[g].astype(int), axis=0) > 0).any()


def test_events_match_the_result(recorded):
    _, result, t = recorded
    for g in range(3):
        mine = t.events["game"] == g
        kinds = t.events["kind"][mine]
        assert (kinds == 0).sum() == result.captures[g]
        assert (kinds == 1).sum() == result.intrusions[g]
        for j, d, step in zip(
            t.events["intruder"][mine], t.events["defender"][mine], t.events["step"][mine]
        ):
            outcome = result.outcome[g, j]
            assert outcome in (CAPTURED, INTRUDED)
            assert d == (result.captured_by[g, j] if outcome == CAPTURED else -1)
            assert t.intruder_alive[g, step - 1, j] and not t.intruder_alive[g, step, j]


def test_npz_round_trip(recorded, tmp_path):
    _, _, t = recorded
    path = tmp_path / "t.npz"
    t.save(path)
    back = load_trajectory(path)
    for name in ("time", "length", "defenders", "intruders", "defender_alive", "targets"):
        assert np.array_equal(getattr(back, name), getattr(t, name)), name
    assert np.array_equal(back.breaching, t.breaching, equal_nan=True)
    for key, values in t.events.items():
        assert np.array_equal(back.events[key], values), key
    assert back.radius == t.radius and back.dt == t.dt and back.meta == {"policy": "expert"}
    with np.load(path) as raw:
        assert raw["defenders_xyz"].shape[-1] == 3
        assert np.allclose(np.linalg.norm(raw["defenders_xyz"], axis=-1), t.radius)


def test_csv_has_a_row_per_agent_and_instant(recorded, tmp_path):
    _, _, t = recorded
    path = tmp_path / "t.csv"
    t.save(path)
    with open(path) as f:
        rows = list(csv.DictReader(f))
    agents = t.defenders.shape[2] + t.intruders.shape[2]
    assert len(rows) == int(t.length.sum()) * agents
    assert {r["agent"] for r in rows} == {"defender", "intruder"}
    assert rows[0]["time"] == "0.0"


def test_a_loaded_trajectory_draws(recorded, tmp_path):
    _, _, t = recorded
    t.save(tmp_path / "t.npz")
    back = load_trajectory(tmp_path / "t.npz")
    history = back.snapshots(1)
    events = plotting.events_from_trajectory(back, 1)
    fig = plotting.plot_top_view(history[-1], back.radius, events=events, history=history)
    fig.canvas.draw()
    with pytest.raises(PerimeterDefenseError):
        back.snapshots(5)


def test_loading_something_else_is_a_clear_error(tmp_path):
    path = tmp_path / "x.npz"
    np.savez(path, a=np.zeros(2))
    with pytest.raises(PerimeterDefenseError, match="not a trajectory"):
        load_trajectory(path)
    with pytest.raises(PerimeterDefenseError, match=".npz"):
        load_trajectory(tmp_path / "x.csv")


def test_cli_trajectory_then_replay(capsys, tmp_path):
    path = tmp_path / "game.npz"
    code = main(
        ["simulate", "--team-size", "4", "--seed", "2", "--trajectory", str(path), "--json"]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    t = load_trajectory(path)
    assert list(t.games) == [0] and t.meta["policy"] == "expert"
    assert int(t.length[0]) == summary["steps"] + 1
    png = tmp_path / "replay.png"
    code = main(["simulate", "--replay", str(path), "--render", str(png), "--json"])
    replay = json.loads(capsys.readouterr().out)
    assert code == 0 and png.stat().st_size > 0
    assert replay["captures"] == summary["captures"] and replay["time"] == summary["time"]


def test_cli_trajectory_of_all_games_and_bad_suffix(capsys, tmp_path):
    path = tmp_path / "all.npz"
    code = main(
        [
            "simulate",
            "--team-size",
            "3",
            "--games",
            "2",
            "--trajectory",
            str(path),
            "--trajectory-games",
            "all",
        ]  # fmt: skip
    )
    assert code == 0 and list(load_trajectory(path).games) == [0, 1]
    capsys.readouterr()
    assert main(["simulate", "--trajectory", str(tmp_path / "t.txt")]) == 2
    assert "--trajectory expects a .npz or .csv" in capsys.readouterr().err
    assert not (tmp_path / "t.txt").exists()


def test_a_small_replay_naming_a_million_agents_is_refused(recorded, tmp_path):
    """Zeros compress a thousandfold: a replay of 30,000 defenders per game fits in a few
    kilobytes, and is refused from its shapes, as simulate refuses such a game."""
    _, _, t = recorded
    path = tmp_path / "t.npz"
    t.save(path)
    with np.load(path) as raw:
        arrays = dict(raw)
    g = arrays["time"].shape[0]
    for key, value in list(arrays.items()):  # one instant of each game
        if value.ndim >= 2 and value.shape[:2] == arrays["time"].shape:
            arrays[key] = value[:, :1]
    arrays["length"] = np.ones(g, dtype=arrays["length"].dtype)
    big = 30_000
    for key in ("defenders", "defender_alive", "targets", "defender_breaching", "defenders_xyz"):
        if key in arrays:
            shape = arrays[key].shape
            arrays[key] = np.zeros((shape[0], 1, big, *shape[3:]), arrays[key].dtype)
    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, **arrays)
    with pytest.raises(PerimeterDefenseError, match="30,000 defenders per game"):
        load_trajectory(bomb)
