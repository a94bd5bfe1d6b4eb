"""Consistent sampling: Gumbel noise fixed per (game, defender, intruder), and the learned
policies that act by a sample of their softmax with it."""

import numpy as np
import pytest

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.sampling import candidate_gumbel, pair_gumbel, pair_uniform

GRID = (np.arange(500)[:, None], np.arange(400)[None, :])


def test_the_noise_is_a_pure_function_of_its_arguments():
    a = pair_uniform(11, 0, *GRID)
    assert np.array_equal(a, pair_uniform(11, 0, *GRID))
    assert ((a > 0) & (a < 1)).all()
    # every argument changes it
    for other in (pair_uniform(12, 0, *GRID), pair_uniform(11, 1, *GRID)):
        assert np.mean(a == other) < 1e-3
    square = a[:400, :400]  # (defender, intruder) is not (intruder, defender)
    assert np.mean(square == square.T) < 3e-3  # the diagonal alone is 2.5e-3


@pytest.mark.parametrize("key", [0, 1, 2**63 - 1])
def test_the_noise_is_standard_gumbel(key):
    g = pair_gumbel(key, 3, *GRID)  # 200,000 draws, fixed: no flakiness
    assert abs(g.mean() - np.euler_gamma) < 0.02
    assert abs(g.std() - np.pi / np.sqrt(6)) < 0.02
    # neighbouring pairs are uncorrelated
    assert abs(np.corrcoef(g[:, :-1].ravel(), g[:, 1:].ravel())[0, 1]) < 0.02


def test_the_argmax_of_noisy_logits_samples_the_softmax():
    logits = np.array([1.0, 0.5, 0.0, -1.0])
    temperature = 0.5
    keys = np.arange(20_000)
    noise = np.stack([pair_gumbel(int(k), 0, 0, np.arange(4)) for k in keys[:2000]])
    more = pair_gumbel(5, np.arange(18_000)[:, None], 0, np.arange(4)[None, :])
    noise = np.concatenate([noise, more])
    choice = (logits + temperature * noise).argmax(-1)
    freq = np.bincount(choice, minlength=4) / len(choice)
    p = np.exp(logits / temperature) / np.exp(logits / temperature).sum()
    assert np.abs(freq - p).max() < 0.015


def test_empty_candidate_slots_get_no_noise():
    candidates = np.array([[[4, -1, 2], [-1, -1, -1]]])
    noise = candidate_gumbel(9, candidates)
    assert noise.shape == candidates.shape
    assert (noise[candidates < 0] == 0).all() and (noise[candidates >= 0] != 0).all()
    # a defender's noise for an intruder does not depend on the slot it sits in
    moved = candidate_gumbel(9, np.array([[[2, 4, -1], [-1, -1, -1]]]))
    assert moved[0, 0, 0] == noise[0, 0, 2] and moved[0, 0, 1] == noise[0, 0, 0]


torch = pytest.importorskip("torch")

from perimeter_defense.policies.registry import make_policy  # noqa: E402
from perimeter_defense.sim.game import Game  # noqa: E402
from perimeter_defense.sim.scenarios import sample_scenario  # noqa: E402


def _decisions(policy, seed=0, n=20):
    game = Game(sample_scenario(n, seed=1, games=2))
    policy.reset(game, np.random.default_rng(seed))
    return game, policy.act(game)


def test_a_sampled_decision_is_a_function_of_the_game_and_its_key():
    first = _decisions(make_policy("gnn-sampled"))[1]
    assert np.array_equal(first, _decisions(make_policy("gnn-sampled"))[1])
    assert not np.array_equal(first, _decisions(make_policy("gnn-sampled"), seed=1)[1])


def test_sampling_spreads_choices_and_a_tiny_temperature_is_the_argmax():
    argmax = _decisions(make_policy("gnn"), n=40)[1]
    assert np.array_equal(argmax, _decisions(make_policy("gnn", temperature=1e-9), n=40)[1])
    hot = [_decisions(make_policy("gnn", temperature=5.0), seed=s, n=40)[1] for s in range(3)]
    assert any(not np.array_equal(h, argmax) for h in hot)
    assert not np.array_equal(hot[0], hot[1])  # another game key, other samples
    for h in hot:  # a sample is still a live candidate
        game = Game(sample_scenario(40, seed=1, games=2))
        b, d = np.nonzero(h >= 0)
        assert game.intruder_alive[b, h[b, d]].all()


def test_the_sampled_entries_fix_their_temperature_and_options_override_it():
    from perimeter_defense.policies.registry import SAMPLING_TEMPERATURE

    assert make_policy("gnn-sampled").temperature == SAMPLING_TEMPERATURE
    assert make_policy("mlp-sampled").temperature == SAMPLING_TEMPERATURE
    assert make_policy("gnn-sampled", temperature=2.0).temperature == 2.0
    assert make_policy("gnn").temperature == 0.0


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.5", True])
def test_a_bad_temperature_is_refused(bad):
    with pytest.raises(PerimeterDefenseError, match="temperature"):
        make_policy("gnn", temperature=bad)
