"""The environments' compiled kernels agree with the simulator's dense reference paths."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense.env.kernels import opponents, perceive
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.perception import PerceptionConfig, forced_path, observe
from perimeter_defense.sim.scenarios import sample_scenario


def _random_states(n: int, m: int, seed: int, strategy: str = "matched"):
    """Games advanced a few random steps, with some agents dead."""
    rng = np.random.default_rng(seed)
    scenario = sample_scenario(n, m, seed=seed, games=6)
    perception = PerceptionConfig(
        field_of_view=float(rng.choice([np.pi, 2 * np.pi, 1.5])),
        n_intruder_features=int(rng.integers(1, m + 3)),
        n_defender_features=int(rng.integers(0, 4)),
    )
    game = Game(scenario, GameConfig(intruder_strategy=strategy), perception)
    game.defender_alive &= rng.random(game.defender_alive.shape) > 0.2
    game.intruder_alive &= rng.random(game.intruder_alive.shape) > 0.2
    for _ in range(int(rng.integers(0, 30))):
        targets = np.where(rng.random((6, n)) < 0.7, rng.integers(0, m, (6, n)), -1)
        game.step(targets)
    return game, rng


@pytest.mark.parametrize("seed", range(6))
def test_perceive_equals_observe(seed):
    game, _ = _random_states(7, 9, seed)
    args = (game.defenders, game.intruders, game.radius, game.defender_alive, game.intruder_alive)
    ref = observe(*args, game.perception_config, method="dense")
    got = perceive(*args, game.perception_config)
    np.testing.assert_array_equal(got.candidates, ref.candidates)
    np.testing.assert_array_equal(got.candidate_mask, ref.candidate_mask)
    np.testing.assert_array_equal(got.neighbours, np.where(ref.neighbour_mask, ref.neighbours, -1))
    np.testing.assert_array_equal(got.neighbour_mask, ref.neighbour_mask)
    np.testing.assert_allclose(got.intruder_features, ref.intruder_features, atol=1e-12)
    np.testing.assert_allclose(got.defender_features, ref.defender_features, atol=1e-12)


@pytest.mark.parametrize("strategy", ["matched", "threat", "radial"])
@pytest.mark.parametrize("seed", range(4))
def test_opponents_equal_the_games_dense_search(strategy, seed):
    game, rng = _random_states(8, 6, seed, strategy)
    targets = np.where(rng.random((6, 8)) < 0.6, rng.integers(0, 6, (6, 8)), -1)
    with forced_path("dense"):
        ref = game.intruder_opponents(targets, method="dense")
        got = opponents(game, targets)
    live = game.intruder_alive
    np.testing.assert_array_equal(np.where(live, got, -1), np.where(live, ref, -1))


def test_the_kernels_perception_is_an_observation_without_its_graphs():
    """One observation type: the kernel returns the simulator's Observation (its per-defender
    arrays), and asking it for what only observe builds is a clear error."""
    from perimeter_defense.env.kernels import perceive
    from perimeter_defense.errors import PerimeterDefenseError
    from perimeter_defense.sim.game import Game
    from perimeter_defense.sim.perception import Observation, PerceptionConfig
    from perimeter_defense.sim.scenarios import sample_scenario

    game = Game(sample_scenario(6, seed=2))
    obs = perceive(
        game.defenders,
        game.intruders,
        game.radius,
        game.defender_alive,
        game.intruder_alive,
        PerceptionConfig(),
    )
    assert isinstance(obs, Observation)
    for name in ("sensed", "adjacency", "graph"):
        with pytest.raises(PerimeterDefenseError, match="per-defender arrays only"):
            getattr(obs, name)
