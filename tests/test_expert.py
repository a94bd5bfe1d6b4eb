"""The expert's maximum matching against brute force over every matching."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense import PerimeterDefenseError, expert_assignment
from perimeter_defense.policies.expert import brute_force_assignment, matching_score


@pytest.mark.parametrize("n, m", [(1, 1), (3, 3), (5, 5), (7, 7), (4, 7), (7, 4), (6, 2), (2, 6)])
def test_expert_matches_brute_force(rng, n, m):
    for _ in range(20 if max(n, m) < 7 else 5):
        payoffs = rng.normal(0.0, 1.0, size=(n, m))
        fast = expert_assignment(payoffs)
        slow = brute_force_assignment(payoffs)
        count, value = matching_score(payoffs, fast)
        ref_count, ref_value = matching_score(payoffs, slow)
        assert count == ref_count
        assert value == pytest.approx(ref_value, abs=1e-9)


def test_expert_respects_the_mask(rng):
    for _ in range(20):
        payoffs = rng.normal(size=(6, 6))
        mask = rng.random((6, 6)) < 0.5
        fast = expert_assignment(payoffs, mask)
        slow = brute_force_assignment(payoffs, mask)
        assert matching_score(payoffs, fast) == pytest.approx(matching_score(payoffs, slow))
        chosen = fast >= 0
        assert mask[np.flatnonzero(chosen), fast[chosen]].all()


def test_assignment_is_one_to_one_and_only_negative(rng):
    payoffs = rng.normal(size=(50, 40))
    targets = expert_assignment(payoffs)
    chosen = targets[targets >= 0]
    assert len(set(chosen.tolist())) == len(chosen)
    assert (payoffs[np.flatnonzero(targets >= 0), chosen] < 0).all()


def test_more_pairs_beat_a_smaller_sum():
    # one pair with payoff -10 versus two pairs with -1 each: the expert takes two pairs
    payoffs = np.array([[-10.0, -1.0], [-1.0, 5.0]])
    targets = expert_assignment(payoffs)
    assert targets.tolist() == [1, 0]


def test_infinite_payoffs_are_never_assigned():
    payoffs = np.array([[np.inf, -1.0], [-2.0, np.inf]])
    assert expert_assignment(payoffs).tolist() == [1, 0]


def test_empty_teams():
    assert expert_assignment(np.zeros((0, 3))).shape == (0,)
    assert expert_assignment(np.zeros((3, 0))).tolist() == [-1, -1, -1]


def test_bad_shapes_are_rejected():
    with pytest.raises(PerimeterDefenseError, match="shape"):
        expert_assignment(np.zeros(3))
    with pytest.raises(PerimeterDefenseError, match="mask shape"):
        expert_assignment(np.zeros((2, 2)), np.zeros((3, 2), dtype=bool))


def test_masked_expert_by_components_matches_the_whole_assignment(rng):
    """Under a sparse candidate mask the expert solves each connected component alone; the
    count and value of its matching equal those of one assignment over every pair."""
    from scipy.optimize import linear_sum_assignment

    for _ in range(30):
        n, m = rng.integers(5, 60, size=2)
        payoffs = rng.normal(size=(n, m))
        mask = rng.random((n, m)) < 3.0 / m
        targets = expert_assignment(payoffs, mask)
        allowed = mask & (payoffs < 0)
        big = 1.0 + 2.0 * min(n, m) * float(np.abs(payoffs).max())
        r, c = linear_sum_assignment(np.where(allowed, payoffs - big, 0.0))
        whole = np.full(n, -1)
        whole[r[allowed[r, c]]] = c[allowed[r, c]]
        assert matching_score(payoffs, targets) == pytest.approx(matching_score(payoffs, whole))
        chosen = targets >= 0
        assert allowed[np.flatnonzero(chosen), targets[chosen]].all()
        assert len(set(targets[chosen].tolist())) == int(chosen.sum())


def test_the_expert_keeps_current_targets_within_the_bonus():
    payoffs = np.array([[-1.0, -1.1], [-1.1, -1.0]])  # swapping gains 0.2 in the sum
    current = np.array([0, 1])
    assert expert_assignment(payoffs).tolist() == [1, 0]
    assert expert_assignment(payoffs, incumbent=current, keep_bonus=0.3).tolist() == [0, 1]
    assert expert_assignment(payoffs, incumbent=current, keep_bonus=0.05).tolist() == [1, 0]
    # the count of pairs still comes first: a kept pair never costs a capture
    two = np.array([[-10.0, -1.0], [-1.0, 5.0]])
    assert expert_assignment(two, incumbent=np.array([0, -1]), keep_bonus=50.0).tolist() == [1, 0]


def test_expert_heading_pursues_only_candidates_and_the_experts_own_when_it_can():
    from perimeter_defense.policies.expert import ExpertPolicy, HeadingExpertPolicy
    from perimeter_defense.sim.game import Game
    from perimeter_defense.sim.scenarios import sample_scenario

    game = Game(sample_scenario(60, seed=3, games=2))
    obs = game.observation()
    chosen = HeadingExpertPolicy().act(game)
    full = ExpertPolicy().act(game)
    is_candidate = (obs.candidates == chosen[..., None]) & obs.candidate_mask
    assert is_candidate.any(-1)[chosen >= 0].all()
    own = ((obs.candidates == full[..., None]) & obs.candidate_mask).any(-1) & (full >= 0)
    assert (chosen[own] == full[own]).all()
