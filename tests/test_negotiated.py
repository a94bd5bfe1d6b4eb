"""--negotiate as an option of every decentralised policy."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.registry import is_known, make_policy, split_spec
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.scenarios import sample_scenario


def test_specs_name_the_option():
    assert split_spec("greedy+negotiate") == ("greedy", True)
    assert split_spec("greedy") == ("greedy", False)
    assert is_known("random+negotiate") and not is_known("moon+negotiate")
    assert make_policy("greedy", negotiate=True).name == "greedy+negotiate"


def test_the_centralised_expert_takes_no_negotiation():
    with pytest.raises(PerimeterDefenseError, match="decentralised"):
        make_policy("expert+negotiate")
    from perimeter_defense.policies.negotiated import NegotiatedPolicy

    for name in ("expert", "expert-window", "expert-heading"):  # built by hand too
        with pytest.raises(PerimeterDefenseError, match=f"{name} is centralised"):
            NegotiatedPolicy(make_policy(name))


def test_a_policy_knows_whether_it_is_centralised_as_its_registry_entry_says():
    from perimeter_defense.policies.registry import POLICIES, policy_spec

    pytest.importorskip("torch")
    for name in POLICIES:
        policy = make_policy(name)
        assert policy.name == name  # the registered name, variants included
        assert policy.centralised == policy_spec(name).centralised, name


def _shared_targets(targets: np.ndarray) -> int:
    t = targets[targets >= 0]
    return int(t.size - np.unique(t).size)


@pytest.mark.parametrize("name", ["greedy", "random"])
def test_negotiation_shares_fewer_targets(name):
    """Greedy defenders pile onto the same intruders; negotiated ones mostly do not."""
    game = Game(sample_scenario(20, seed=3, games=4))
    plain, settled = make_policy(name), make_policy(f"{name}+negotiate")
    for policy in (plain, settled):
        policy.reset(game, np.random.default_rng(0))
    before = sum(_shared_targets(t) for t in plain.act(game))
    after = sum(_shared_targets(t) for t in settled.act(game))
    assert after < before


def test_a_negotiated_game_plays_to_the_end():
    result = play(sample_scenario(6, seed=1), make_policy("random+negotiate"), seed=1)
    assert int(result.captures[0]) + int(result.intrusions[0]) + int(result.unresolved[0]) == 6
