"""Candidates by azimuth: the compiled walk against the dense sort, the coordination network's
inputs and recipes that use it, and the baselines given the same candidates."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.sim import spatial
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.perception import (
    PerceptionConfig,
    nearest_in_azimuth_reference,
    with_candidates,
)
from perimeter_defense.sim.scenarios import sample_scenario


def _random_case(rng: np.random.Generator):
    b, n, m = int(rng.integers(1, 3)), int(rng.integers(1, 30)), int(rng.integers(0, 40))
    defenders = np.stack(
        [rng.uniform(-np.pi, np.pi, (b, n)), rng.uniform(0, np.pi / 2, (b, n))], -1
    )
    if rng.random() < 0.3:
        defenders[..., 0] = np.round(defenders[..., 0], 1)  # defenders on the same azimuth
    intruders = rng.uniform(-6, 6, (b, m, 2))
    if rng.random() < 0.3 and m > 1:
        intruders[:, : m // 2] = intruders[:, :1]  # intruders on one point: exact ties
    config = PerceptionConfig(
        field_of_view=float(rng.choice([np.pi, 2 * np.pi, 1.0])),
        sensing_range=float(rng.choice([np.inf, 3.0])),
        n_intruder_features=int(rng.integers(1, 12)),
    )
    alive = rng.random((b, n)) < 0.8, rng.random((b, m)) < 0.8
    return defenders, intruders, 2.0, *alive, config


@pytest.mark.parametrize("seed", range(6))
def test_the_azimuth_walk_equals_the_dense_sort(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        defenders, intruders, radius, d_alive, i_alive, config = _random_case(rng)
        k = min(config.n_intruder_features, intruders.shape[1])
        ref, ref_valid = nearest_in_azimuth_reference(
            defenders, intruders, radius, d_alive, i_alive, config
        )
        fast, valid = spatial.nearest_in_azimuth(
            defenders,
            intruders,
            radius,
            d_alive,
            i_alive,
            config.field_of_view,
            config.sensing_range,
            k,
        )
        np.testing.assert_array_equal(valid, ref_valid)
        np.testing.assert_array_equal(np.where(valid, fast, 0), np.where(ref_valid, ref, 0))


def test_azimuth_candidates_are_the_sensed_intruders_nearest_in_azimuth_clockwise():
    game = Game(sample_scenario(60, seed=3, games=2))
    game.intruder_alive[:, ::7] = False
    obs = game.observation()
    assert with_candidates(obs, "distance", *_state(game)) is obs
    az = with_candidates(obs, "azimuth", *_state(game))
    np.testing.assert_array_equal(az.neighbours, obs.neighbours)
    psi_a = np.arctan2(game.intruders[..., 1], game.intruders[..., 0])
    gap = np.abs(wrap_angle(psi_a[:, None, :] - game.defenders[..., 0:1]))
    gap = np.where(obs.sensed, gap, np.inf)
    kth = np.sort(gap, -1)[..., 9]
    bi, ni, si = np.nonzero(az.candidate_mask)
    assert (gap[bi, ni, az.candidates[bi, ni, si]] <= kth[bi, ni]).all()
    rel = np.where(az.candidate_mask, az.intruder_features[..., 0], -np.inf)
    assert (np.diff(rel, axis=-1)[az.candidate_mask[..., 1:]] <= 0).all()  # clockwise
    # the nearest in azimuth are not the nearest: the view differs from the paper's
    assert not np.array_equal(np.sort(az.candidates, -1), np.sort(obs.candidates, -1))
    with pytest.raises(PerimeterDefenseError, match="'north'"):
        with_candidates(obs, "north", *_state(game))


@pytest.mark.parametrize("n, seed", [(3, 0), (40, 1), (400, 2)])
def test_mixed_candidates_are_the_nearest_half_then_the_nearest_in_azimuth(n, seed):
    from perimeter_defense.sim.perception import sensed_intruders

    game = Game(sample_scenario(n, seed=seed, games=2))
    game.intruder_alive[:, ::5] = False
    obs = game.observation()
    mixed = with_candidates(obs, "mixed", *_state(game))
    sensed, distance = sensed_intruders(*_state(game))
    psi_a = np.arctan2(game.intruders[..., 1], game.intruders[..., 0])
    gap = np.abs(wrap_angle(psi_a[:, None, :] - game.defenders[..., 0:1]))
    k = min(10, n)
    for b in range(2):
        for i in range(n):
            own = np.flatnonzero(sensed[b, i])
            near = own[np.argsort(distance[b, i, own], kind="stable")][: k // 2]
            rest = [j for j in own[np.argsort(gap[b, i, own], kind="stable")] if j not in near]
            want = set(near) | set(rest[: k - len(near)])
            got = set(mixed.candidates[b, i][mixed.candidate_mask[b, i]])
            assert got == want


def _state(game: Game):
    return (
        game.defenders,
        game.intruders,
        game.radius,
        game.defender_alive,
        game.intruder_alive,
        game.perception_config,
    )


def test_the_coordination_inputs_and_configs_carry_the_candidate_order():
    from perimeter_defense.learn.coordination import CoordConfig
    from perimeter_defense.learn.coordination_inputs import coord_inputs
    from perimeter_defense.learn.dagger_config import DaggerConfig

    game = Game(sample_scenario(40, seed=4))
    _, obs = coord_inputs(game, None, candidates="azimuth")
    expected = with_candidates(game.observation(), "azimuth", *_state(game))
    np.testing.assert_array_equal(obs.candidates, expected.candidates)
    assert "candidates" not in DaggerConfig().to_json()  # earlier recipes keep their checksum
    config = DaggerConfig(candidates="azimuth")
    assert config.to_json()["candidates"] == "azimuth"
    assert config.network().candidates == "azimuth"
    with pytest.raises(PerimeterDefenseError, match="'east'"):
        CoordConfig(candidates="east")
    with pytest.raises(PerimeterDefenseError, match="'east'"):
        DaggerConfig(candidates="east")


@pytest.mark.parametrize("n", [6, 150])
def test_azimuth_baselines_choose_among_the_azimuth_candidates(n):
    from perimeter_defense.policies.registry import make_policy, policy_spec

    game = Game(sample_scenario(n, seed=5))
    az = with_candidates(game.observation(), "azimuth", *_state(game))
    picker = make_policy("random-azimuth")
    picker.reset(game, np.random.default_rng(0))
    for targets in (picker.act(game), make_policy("greedy-azimuth").act(game)):
        bi, ni = np.nonzero(targets >= 0)
        assert bi.size == game.defender_alive.sum()
        assert (az.candidates[bi, ni] == targets[bi, ni, None]).any(-1).all()
    greedy = make_policy("greedy-azimuth").act(game)
    p = np.take_along_axis(game.payoffs(), np.maximum(az.candidates, 0), -1)
    best = np.take_along_axis(
        az.candidates, np.argmin(np.where(az.candidate_mask, p, np.inf), -1)[..., None], -1
    )
    np.testing.assert_array_equal(greedy, best[..., 0])
    assert policy_spec("random-azimuth").perception == "wide"
