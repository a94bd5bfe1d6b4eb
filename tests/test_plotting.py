"""Pictures render at toy size, files are written atomically, events match the game's outcome."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from perimeter_defense import plotting
from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.baselines import RandomPolicy
from perimeter_defense.policies.expert import ExpertPolicy
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.outcome import Snapshot
from perimeter_defense.sim.scenarios import sample_scenario


@pytest.fixture(scope="module")
def result():
    """A recorded 4-vs-4 game with both captures and intrusions."""
    return play(sample_scenario(4, seed=1), RandomPolicy(), seed=1, record=True, record_every=5)


def _snapshot(time, defenders, intruders, d_alive, a_alive) -> Snapshot:
    m = len(a_alive)
    return Snapshot(
        time,
        np.asarray(defenders, float),
        np.asarray(intruders, float),
        np.asarray(d_alive, bool),
        np.asarray(a_alive, bool),
        np.full(m, np.nan),
        np.full(len(d_alive), -1),
    )


def _no_temp_files(folder) -> bool:
    return not [p for p in folder.iterdir() if p.name.startswith(".")]


def test_top_view_returns_figure_at_every_stage(result):
    events = plotting.events_from_result(result)
    for snapshot in (
        result.history[0],
        result.history[len(result.history) // 2],
        result.history[-1],
    ):
        fig = plotting.plot_top_view(
            snapshot, result.radius, title="toy", events=events, history=result.history
        )
        assert isinstance(fig, Figure)
        fig.canvas.draw()


def test_top_view_draws_one_marker_per_event(result):
    events = plotting.events_from_result(result)
    fig = plotting.plot_top_view(result.history[-1], result.radius, events=events)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert f"Capture ({int(result.captures[0])})" in texts
    assert f"Intrusion ({int(result.intrusions[0])})" in texts
    # at the start nothing has happened yet: later events are not drawn, nor listed
    fig = plotting.plot_top_view(result.history[0], result.radius, events=events)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert not [t for t in texts if t.startswith(("Capture", "Intrusion"))]


def test_top_view_into_given_axes(result):
    fig = Figure()
    ax = fig.add_subplot()
    assert plotting.plot_top_view(result.history[0], result.radius, ax=ax) is fig


def test_3d_view_returns_figure(result):
    fig = plotting.plot_3d_view(
        result.history[1], result.radius, title="toy", events=plotting.events_from_result(result)
    )
    assert isinstance(fig, Figure)
    fig.canvas.draw()


def test_no_pyplot_figures_are_left_open(result):
    plotting.plot_top_view(result.history[0], result.radius)
    plotting.plot_3d_view(result.history[0], result.radius)
    if "matplotlib.pyplot" in sys.modules:
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_events_from_history_match_the_game_outcome(seed):
    res = play(
        sample_scenario(5, seed=seed), RandomPolicy(), seed=seed, record=True, record_every=3
    )
    exact = {(e.intruder, e.kind, e.defender) for e in plotting.events_from_result(res)}
    rebuilt = {(e.intruder, e.kind, e.defender) for e in plotting.events_from_history(res.history)}
    assert rebuilt == exact
    assert len(exact) == int(res.captures[0] + res.intrusions[0])


def test_events_from_hand_made_history():
    # step 1: defender 0 and intruder 1 vanish together (capture), intruder 0 alone (intrusion)
    d = [[0.0, 0.0], [2.0, 0.5]]
    before = _snapshot(0.0, d, [[1.2, 0.0], [0.0, 1.01]], [True, True], [True, True])
    after = _snapshot(
        0.1, [[1.57, 0.0], [2.0, 0.5]], [[1.0, 0.0], [0.0, 1.0]], [False, True], [False, False]
    )
    events = sorted(plotting.events_from_history([before, after]), key=lambda e: e.intruder)
    assert [(e.kind, e.defender) for e in events] == [("intrusion", -1), ("capture", 0)]
    assert events[1].time == pytest.approx(0.1) and events[1].y == pytest.approx(1.0)
    assert plotting.events_from_history([before]) == []


def test_bad_radius_is_a_user_error(result):
    with pytest.raises(PerimeterDefenseError, match="radius"):
        plotting.plot_top_view(result.history[0], -1.0)


def test_save_figure_writes_png_atomically(result, tmp_path):
    path = tmp_path / "sub" / "top.png"
    plotting.save_figure(plotting.plot_top_view(result.history[-1], result.radius), path)
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size[0] > 100
    assert _no_temp_files(path.parent)


def test_save_animation_writes_gif_with_bounded_frames(result, tmp_path):
    path = tmp_path / "game.gif"
    plotting.save_animation(result.history, result.radius, path, title="toy", max_frames=6)
    with Image.open(path) as image:
        assert image.format == "GIF"
        assert 2 <= image.n_frames <= 6
    assert _no_temp_files(tmp_path)


def test_frame_subsampling_keeps_first_and_last():
    frames = plotting._frame_indices(1000, 200)
    assert len(frames) <= 200 and frames[0] == 0 and frames[-1] == 999
    assert list(plotting._frame_indices(5, 200)) == [0, 1, 2, 3, 4]


def test_animation_of_nothing_is_a_user_error(tmp_path):
    with pytest.raises(PerimeterDefenseError, match="empty history"):
        plotting.save_animation([], 1.0, tmp_path / "x.gif")
    assert not (tmp_path / "x.gif").exists()


def test_expert_game_pictures_show_its_captures(tmp_path):
    res = play(sample_scenario(3, seed=0), ExpertPolicy(), record=True)
    kinds = [e.kind for e in plotting.events_from_history(res.history)]
    assert kinds.count("capture") == int(res.captures[0])


def test_cli_simulate_writes_all_pictures(tmp_path, capsys):
    top, view3d, gif = tmp_path / "top.png", tmp_path / "dome.png", tmp_path / "game.gif"
    code = main(
        [
            "simulate",
            "--team-size",
            "3",
            "--seed",
            "2",
            "--scenario-family",
            "annulus",  # intruders start near the dome: a short game, few frames
            "--no-progress",
            "--render",
            str(top),
            "--render-3d",
            str(view3d),
            "--animate",
            str(gif),
        ]
    )
    assert code == 0
    assert "captures" in capsys.readouterr().out
    for path, fmt in ((top, "PNG"), (view3d, "PNG"), (gif, "GIF")):
        with Image.open(path) as image:
            assert image.format == fmt
    assert _no_temp_files(tmp_path)


def test_cli_rejects_wrong_picture_suffix(tmp_path, capsys):
    assert main(["simulate", "--team-size", "2", "--render", str(tmp_path / "x.gif")]) == 2
    assert "--render expects a .png file" in capsys.readouterr().err


def test_every_registered_policy_has_its_own_colour_and_marker():
    from perimeter_defense.plotting.style import POLICY_STYLES, policy_style
    from perimeter_defense.policies.registry import policy_names

    styles = [policy_style(name) for name in policy_names()]
    assert set(policy_names()) <= set(POLICY_STYLES)
    assert len({s["color"] for s in styles}) == len(styles)
    assert len({s["marker"] for s in styles}) == len(styles)
    negotiated = policy_style("greedy+negotiate")
    assert negotiated["color"] == policy_style("greedy")["color"]
    assert negotiated["linestyle"] == "--"
    assert policy_style("my-net") == policy_style("my-net")  # unknown names: stable


def test_fraction_by_team_size_draws_each_policy_in_its_style():
    from matplotlib.colors import to_rgba

    from perimeter_defense.experiments import figures
    from perimeter_defense.plotting.style import policy_style

    policies = ("gnn", "mlp-paper", "expert")
    rows = [
        {"policy": p, "team_size": n, "n_intruders": n, "seed": s, "captures": (s + k) % (n + 1)}
        for k, p in enumerate(policies)
        for n in (2, 4, 20)
        for s in range(3)
    ]
    fig = figures.plot_fraction_by_team_size(rows)
    assert "95% confidence interval of the mean" in fig.get_suptitle()
    for ax in fig.axes:
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert set(lines) == set(policies)
        for name, line in lines.items():
            assert to_rgba(line.get_color()) == to_rgba(policy_style(name)["color"])
            assert line.get_marker() == policy_style(name)["marker"]
        assert len(ax.collections) == len(policies)  # one bar of intervals per policy


def test_mean_intervals_are_student_t_intervals_of_the_mean():
    from scipy import stats

    from perimeter_defense.experiments import figures

    captures = [0, 1, 1, 2]
    rows = [
        {"policy": "gnn", "team_size": 2, "n_intruders": 2, "seed": s, "captures": c}
        for s, c in enumerate(captures)
    ]
    xs, mean, half = figures.mean_intervals(rows, "team_size", "policy")["gnn"]
    f = np.asarray(captures) / 2
    expected = stats.t.ppf(0.975, 3) * f.std(ddof=1) / 2
    assert xs.tolist() == [2.0] and mean[0] == pytest.approx(f.mean())
    assert half[0] == pytest.approx(expected)
