"""Duplicate pursuit: intruders chased by two or more defenders."""

from __future__ import annotations

import numpy as np

from perimeter_defense.experiments.pursuit import duplicate_pursuit, pursuit_counts


def test_counts_pursuers_per_intruder():
    assert pursuit_counts(np.array([0, 0, 1, -1, 2, 2, 2]), 4) == (6, 3, 2)
    assert pursuit_counts(np.array([-1, -1]), 3) == (0, 0, 0)


def test_the_expert_never_sends_two_defenders_after_one_intruder():
    out = duplicate_pursuit("expert", 10, 2, seed=5)
    assert out["duplicate_fraction"] == 0.0
    assert len(out["fraction_caught_per_game"]) == 2


def test_greedy_sends_many():
    assert duplicate_pursuit("greedy", 20, 1, seed=5)["duplicate_fraction"] > 0.3


def test_switches_count_leaving_a_live_target():
    from perimeter_defense.experiments.pursuit import PursuitTally
    from perimeter_defense.sim.game import Game
    from perimeter_defense.sim.scenarios import sample_scenario

    game = Game(sample_scenario(3, seed=0))
    tally = PursuitTally()
    tally(game, np.array([[0, 1, -1]]))
    tally(game, np.array([[1, 1, 2]]))  # defender 0 leaves intruder 0, which is alive
    assert tally.switches == 1 and tally.defenders == 5
    assert duplicate_pursuit("random", 10, 1, seed=5)["switch_fraction"] == 0.0


def test_candidate_sharing_counts_defenders_per_candidate():
    from perimeter_defense.experiments.pursuit import candidate_sharing

    small, large = candidate_sharing(10, seed=1), candidate_sharing(200, seed=1)
    assert 1 <= small["defenders_per_candidate"] <= 10
    assert large["defenders_per_candidate"] > small["defenders_per_candidate"]
    assert 0 <= large["pairs_within_hops"] <= small["pairs_within_hops"] <= 1
