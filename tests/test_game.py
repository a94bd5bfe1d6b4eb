"""The batched game: the expert's oracle, determinism, integration accuracy, rules."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense import (
    GameConfig,
    PerimeterDefenseError,
    Scenario,
    expert_assignment,
    make_policy,
    payoff_matrix,
    play,
    sample_scenario,
)
from perimeter_defense.policies.expert import matching_score
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED


def predicted_captures(scenario: Scenario) -> np.ndarray:
    """Negative-payoff pairs of the expert's matching at t = 0, per game."""
    p = payoff_matrix(scenario.defenders, scenario.intruders, scenario.radius)
    return np.array([matching_score(p[k], expert_assignment(p[k]))[0] for k in range(len(p))])


@pytest.mark.parametrize("n", [4, 10])
def test_expert_captures_at_least_its_prediction(n):
    scenario = sample_scenario(n, seed=100, games=30)
    result = play(scenario, make_policy("expert"))
    predicted = predicted_captures(scenario)
    assert (result.captures >= predicted).all()
    assert (result.captures == predicted).mean() >= 0.9


def test_same_seed_same_trajectory():
    scenario = sample_scenario(10, seed=7, games=3)
    for name in ("expert", "greedy", "random"):
        a = play(scenario, make_policy(name), seed=1, record=True)
        b = play(scenario, make_policy(name), seed=1, record=True)
        np.testing.assert_array_equal(a.captures, b.captures)
        np.testing.assert_array_equal(a.defenders, b.defenders)
        np.testing.assert_array_equal(a.intruders, b.intruders)
        assert len(a.history) == len(b.history)
        for x, y in zip(a.history, b.history):
            np.testing.assert_array_equal(x.defenders, y.defenders)


def test_captures_are_stable_when_dt_is_halved():
    scenario = sample_scenario(10, seed=200, games=20)
    coarse = play(scenario, make_policy("expert"), GameConfig(dt=0.01))
    fine = play(scenario, make_policy("expert"), GameConfig(dt=0.005))
    assert (coarse.captures == fine.captures).mean() >= 0.9
    assert abs(int(coarse.captures.sum()) - int(fine.captures.sum())) <= 2


@pytest.mark.parametrize("strategy", ["matched", "threat", "radial"])
@pytest.mark.parametrize("policy", ["expert", "greedy", "random"])
def test_every_intruder_is_accounted_for(strategy, policy):
    scenario = sample_scenario(8, 6, seed=3, games=2)
    result = play(scenario, make_policy(policy), GameConfig(intruder_strategy=strategy))
    assert ((result.captures + result.intrusions + result.unresolved) == 6).all()
    # one-to-one captures: a defender consumes at most one intruder
    for k in range(2):
        by = result.captured_by[k][result.outcome[k] == CAPTURED]
        assert len(set(by.tolist())) == len(by)


def test_defenders_stay_on_the_dome_and_intruders_outside():
    game = Game(sample_scenario(10, seed=4, games=2), GameConfig())
    policy = make_policy("expert")
    policy.reset(game, np.random.default_rng(0))
    for _ in range(300):
        game.step(policy.act(game))
        phi = game.defenders[..., 1]
        assert (phi >= 0).all() and (phi <= np.pi / 2 + 1e-12).all()
        r = np.hypot(game.intruders[..., 0], game.intruders[..., 1])
        assert (r[game.intruder_alive] > game.radius).all()


def test_radial_intruders_against_no_defenders_all_intrude():
    scenario = sample_scenario(0, 5, seed=1, radius=1.0)
    result = play(scenario, make_policy("expert"), GameConfig(intruder_strategy="radial"))
    assert result.intrusions.tolist() == [5]
    # each needed (r - R) / v_A seconds, so the game lasted as long as the farthest one
    r = np.hypot(scenario.intruders[0, :, 0], scenario.intruders[0, :, 1])
    assert result.time[0] == pytest.approx(r.max() - 1.0, abs=0.02)


def test_a_defender_waiting_on_the_breaching_point_captures():
    # defender on the base circle right in front of the intruder: the intruder veers to a side
    # breaching point (where the defender must travel), and is caught there
    scenario = Scenario(1.0, np.array([[[0.0, 0.0]]]), np.array([[[3.0, 0.0]]]))
    result = play(scenario, make_policy("expert"))
    assert result.captures.tolist() == [1]
    assert 2.0 < result.time[0] < 3.0


def test_an_unbeatable_intruder_intrudes():
    # defender on the far side, intruder just outside: the payoff is positive
    scenario = Scenario(1.0, np.array([[[np.pi, 0.0]]]), np.array([[[1.2, 0.0]]]))
    assert payoff_matrix(scenario.defenders, scenario.intruders, 1.0)[0, 0, 0] > 0
    result = play(scenario, make_policy("greedy"))
    assert result.intrusions.tolist() == [1]
    assert result.outcome[0, 0] == INTRUDED


def test_horizon_leaves_intruders_unresolved():
    scenario = sample_scenario(5, seed=0)
    result = play(scenario, make_policy("expert"), GameConfig(t_max=0.5))
    assert result.unresolved.sum() > 0
    assert result.time[0] == pytest.approx(0.5)


def test_finished_games_stop_while_others_go_on():
    scenario = sample_scenario(6, seed=11, games=4)
    batch = play(scenario, make_policy("expert"))
    for k in range(4):
        single = play(scenario.game(k), make_policy("expert"))
        assert single.captures[0] == batch.captures[k]
        assert single.steps[0] == batch.steps[k]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dt": 0.02}, "too large"),
        ({"capture_radius": 0.0}, "capture_radius"),
        ({"defender_speed": float("nan")}, "defender_speed"),
        ({"intruder_strategy": "sneaky"}, "unknown intruder strategy"),
        ({"replan_every": 0}, "replan_every"),
    ],
)
def test_bad_game_settings_are_rejected(kwargs, message):
    with pytest.raises(PerimeterDefenseError, match=message):
        GameConfig(**kwargs)


def test_targets_of_the_wrong_shape_are_rejected():
    game = Game(sample_scenario(4, seed=0), GameConfig())
    with pytest.raises(PerimeterDefenseError, match="shape"):
        game.step(np.zeros((1, 3), dtype=int))


def test_an_expert_game_does_not_import_torch():
    """The simulator, the policies registry and the expert stand without PyTorch."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from perimeter_defense import make_policy, play, sample_scenario\n"
        "play(sample_scenario(4, seed=0), make_policy('expert'))\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
