"""Labels of the coordination network: the three kinds of expert, against slow references."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense.learn.coordination_inputs import label_states
from perimeter_defense.policies.expert import expert_assignment
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.scenarios import sample_scenario
from perimeter_defense.sim.solver import solve_pairs


@pytest.mark.parametrize("n, seed", [(10, 0), (60, 1), (200, 2)])
def test_heading_labels_follow_the_full_matching_one_defender_at_a_time(n, seed):
    game = Game(sample_scenario(n, seed=seed))
    obs = game.observation()
    f = obs.candidates.shape[-1]
    heading = label_states(game, obs, "heading").label.reshape(n)
    full = label_states(game, obs, "all").label.reshape(n)
    targets = expert_assignment(game.negative_payoffs()[0])
    r = game.radius
    for i in range(n):
        cands = [int(c) for c, ok in zip(obs.candidates[0, i], obs.candidate_mask[0, i]) if ok]
        if full[i] >= 0 or not cands:  # a candidate target (or hold): the same label
            assert heading[i] == full[i]
            continue
        # slow reference: the candidate whose breaching azimuth is nearest the target's
        me = game.defenders[0, i]
        aim = solve_pairs(me, game.intruders[0, targets[i]], r)[0]
        gaps = [abs(wrap_angle(solve_pairs(me, game.intruders[0, c], r)[0] - aim)) for c in cands]
        assert 0 <= heading[i] < f
        assert obs.candidates[0, i, heading[i]] == cands[int(np.argmin(gaps))]


def test_candidates_labels_are_always_a_choice_the_defender_has():
    game = Game(sample_scenario(80, seed=4))
    obs = game.observation()
    labels = label_states(game, obs, "candidates").label.reshape(80)
    f = obs.candidates.shape[-1]
    assert ((labels >= 0) & (labels <= f)).all()
    chosen = labels[labels < f]
    assert len(chosen) > 0


@pytest.mark.parametrize("n", [10, 120])
def test_one_solver_call_gives_the_payoffs_of_the_reference(n):
    """The payoff channel (over R) equals :func:`local_candidate_payoffs`, the breaching
    channel the azimuth that solving each pair alone gives."""
    from perimeter_defense.learn.coordination_inputs import coord_inputs
    from perimeter_defense.learn.features import local_candidate_payoffs

    game = Game(sample_scenario(n, seed=2, games=2))
    x, obs = coord_inputs(game, None, lengths="radius")
    ref = local_candidate_payoffs(obs, game.defenders, game.intruders, game.radius, 1.0)
    assert np.array_equal(x.cand[..., 3].reshape(ref.shape), ref)
    b, i, k = (int(v[0]) for v in np.nonzero(obs.candidate_mask))
    me, them = game.defenders[b, i], game.intruders[b, obs.candidates[b, i, k]]
    want = wrap_angle(solve_pairs(me, them, game.radius)[0] - me[0])  # the arc over R
    arc = x.cand.reshape(*obs.candidates.shape, -1)[b, i, k, 8]
    assert arc == pytest.approx(want, abs=1e-5)
