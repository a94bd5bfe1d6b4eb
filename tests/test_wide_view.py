"""The wide view of the coordination network and the training options beside it: soft heading
labels, validation by whole games, defender messages (tiny sizes)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from perimeter_defense.learn.coordination_inputs import GAP_NONE, label_states
from perimeter_defense.learn.dagger_config import DaggerConfig
from perimeter_defense.learn.wide_view import (
    ARC_BINS,
    PER_BIN,
    WIDE_CHANNELS,
    wide_view,
    wide_view_reference,
)
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.perception import PerceptionConfig
from perimeter_defense.sim.scenarios import sample_scenario


def _thinned(n: int, seed: int, games: int = 2) -> Game:
    game = Game(sample_scenario(n, seed=seed, games=games))
    rng = np.random.default_rng(seed)
    game.intruder_alive[rng.random(game.intruder_alive.shape) < 0.2] = False
    game.defender_alive[rng.random(game.defender_alive.shape) < 0.2] = False
    return game


@pytest.mark.parametrize("n, seed", [(1, 0), (6, 1), (40, 2), (300, 3)])
def test_the_compiled_wide_view_equals_the_reference(n, seed):
    game = _thinned(n, seed)
    obs = game.observation()
    fast = wide_view(game, obs)
    assert fast.shape == (2, n, WIDE_CHANNELS) and fast.dtype == np.float32
    np.testing.assert_array_equal(fast, wide_view_reference(game, obs))
    assert (fast[~game.defender_alive] == 0).all()


def test_the_wide_view_counts_every_sensed_intruder_once_per_distance_band():
    game = _thinned(60, 4, games=1)
    obs = game.observation()
    view = np.expm1(wide_view(game, obs).astype(np.float64))
    bands = view[..., : ARC_BINS * PER_BIN].reshape(*view.shape[:2], ARC_BINS, PER_BIN)
    alive = game.defender_alive
    total = obs.sensed.sum(-1)
    np.testing.assert_allclose(bands[..., :-1].sum((-1, -2))[alive], total[alive], atol=1e-3)
    np.testing.assert_allclose(view[..., -2][alive], total[alive], atol=1e-3)
    # the reachable count is a part of each bin's count
    assert (bands[..., -1] <= bands[..., :-1].sum(-1) + 1e-3).all()


def test_a_narrow_field_of_view_takes_the_reference_path():
    game = Game(sample_scenario(20, seed=5), perception=PerceptionConfig(field_of_view=np.pi / 2))
    obs = game.observation()
    np.testing.assert_array_equal(wide_view(game, obs), wide_view_reference(game, obs))


def test_heading_labels_have_zero_gap_at_the_nearest_candidate():
    game = Game(sample_scenario(40, seed=6))
    obs = game.observation()
    labels = label_states(game, obs, "heading")
    f = obs.candidates.shape[-1]
    pursue = (labels.label >= 0) & (labels.label < f)
    assert pursue.any()
    chosen = labels.gap[pursue, labels.label[pursue]]
    assert np.allclose(chosen, labels.gap[pursue].min(-1))
    assert np.isfinite(labels.arc[pursue]).all() and (np.abs(labels.arc[pursue]) < 7).all()


torch = pytest.importorskip("torch")

from perimeter_defense.learn.coordination import (  # noqa: E402
    CoordConfig,
    CoordinationNetwork,
    coord_inputs,
    load_coord,
    save_coord,
)
from perimeter_defense.learn.coordination_training import (  # noqa: E402
    soft_targets,
    split,
)

STATE = CoordConfig(hidden=24, message=12, rounds=2, wide=True, defender_rounds=2, aim_head=True)


@pytest.mark.parametrize("n, seed", [(5, 0), (40, 1), (150, 2)])
def test_fused_inference_equals_the_reference_with_a_defender_state(n, seed):
    torch.manual_seed(seed)
    model = CoordinationNetwork(STATE).eval()
    x, _ = coord_inputs(_thinned(n, seed), None, wide=True)
    with torch.no_grad():
        ref, aim = model(**x.torch(), with_aim=True)
    fast = model.decide(**x.torch())
    np.testing.assert_allclose(fast.numpy(), ref.numpy(), rtol=1e-4, atol=1e-4)
    assert aim.shape == (x.cmask.shape[0],)


def test_a_state_network_without_its_wide_view_is_refused():
    model = CoordinationNetwork(STATE).eval()
    x, _ = coord_inputs(Game(sample_scenario(6, seed=0)), None)
    with pytest.raises(Exception, match="wide view"):
        model.decide(**x.torch())


def test_a_state_network_round_trips_through_its_checkpoint(tmp_path):
    model = CoordinationNetwork(STATE)
    save_coord(model, tmp_path / "m.pt")
    again, _ = load_coord(tmp_path / "m.pt")
    assert again.config == STATE


def test_decisions_reach_no_farther_than_all_message_rounds():
    """Defender rounds and candidate rounds are hops both: 2 + 2 = 4 here."""
    from tests.test_coordination import hops_from

    torch.manual_seed(3)
    model = CoordinationNetwork(STATE).eval()
    game = Game(sample_scenario(100, seed=3))
    x, obs = coord_inputs(game, None, wide=True)
    before = model.decide(**x.torch()).numpy()
    adjacency = obs.adjacency[0]
    checked = 0
    for i in range(0, 100, 9):
        far = np.flatnonzero(hops_from(adjacency, i) > 4)
        if far.size == 0:
            continue
        moved = Game(sample_scenario(100, seed=3))
        moved.defenders[0, far, 0] += 1e-4
        y, obs2 = coord_inputs(moved, None, wide=True)
        assert np.array_equal(obs2.adjacency, obs.adjacency)
        after = model.decide(**y.torch()).numpy()
        np.testing.assert_allclose(after[i], before[i], rtol=0, atol=1e-5)
        checked += 1
    assert checked > 0


def test_soft_targets_are_distributions_that_harden_as_the_temperature_falls():
    label = torch.tensor([0, 2, 3, -1])
    cmask = torch.tensor([[True, True, True]] * 4)
    gap = torch.tensor([[0.0, 0.1, 5.0], [3.0, 0.2, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    q = soft_targets(label, gap, cmask, 0.5)
    assert torch.allclose(q[:3].sum(-1), torch.ones(3)) and (q[3] == 0).all()
    assert q[0, 1] > 0.3 and q[0, 2] < 1e-3  # the near tie shares the credit
    assert torch.equal(q[2], torch.tensor([0.0, 0.0, 0.0, 1.0]))  # hold stays one-hot
    hard = soft_targets(label, gap, cmask, 1e-4)
    assert torch.allclose(hard[1], torch.tensor([0.0, 0.0, 1.0, 0.0]))
    unknown = torch.full((1, 3), GAP_NONE)
    q = soft_targets(torch.tensor([1]), unknown, cmask[:1], 0.5)
    assert torch.equal(q[0], torch.tensor([0.0, 1.0, 0.0, 0.0]))  # no geometry: the label


def test_validation_by_games_keeps_every_game_on_one_side():
    s = 60
    g = {"label": np.zeros((s, 3)), "game": np.repeat(np.arange(12), 5)}
    tr, va = split({3: g}, 0.1, seed=0, by="games")
    assert set(tr[3]["game"]).isdisjoint(va[3]["game"]) and len(set(va[3]["game"])) == 1
    few = {"label": np.zeros((8, 3)), "game": np.repeat(np.arange(2), 4)}
    tr, va = split({3: few}, 0.1, seed=0, by="games")
    assert 3 not in va and len(tr[3]["label"]) == 8


def test_recipes_record_the_new_options_only_when_set():
    """A recipe of release 0.3.0 keeps its checksum; a recipe that sets an option records it."""
    old = DaggerConfig().to_json()
    assert not {"wide_view", "defender_rounds", "label_temperature"} & set(old)
    new = replace(DaggerConfig(), wide_view=True, label_temperature=0.5).to_json()
    assert new["wide_view"] is True and new["label_temperature"] == 0.5
    json.dumps(new)


@pytest.mark.parametrize(
    "field, value", [("defender_rounds", -1), ("label_temperature", float("nan"))]
)
def test_bad_recipe_options_are_refused(field, value):
    with pytest.raises(Exception, match=field):
        replace(DaggerConfig(), **{field: value})


def test_a_tiny_wide_run_trains_and_plays(tmp_path):
    from perimeter_defense.learn.coordination_policy import CoordinationPolicy
    from perimeter_defense.learn.dagger import run_dagger

    config = replace(
        DaggerConfig(),
        rounds=1,
        sizes=((4, 2), (12, 5, 60)),
        epochs=1,
        epochs_later=1,
        hidden=8,
        message=4,
        rounds_mp=1,
        expert_sees="heading",
        wide_view=True,
        defender_rounds=1,
        label_temperature=0.5,
        aim_weight=0.1,
        validation="games",
        rollout_replan_every=10,
        calibrated_sizes=((6, 5, 40),),
    )
    result = run_dagger(config, tmp_path / "run", log=None)
    history = result["rounds"][-1]["history"][-1]
    assert {"12", "c6"} <= set(history["val_acc"])
    assert "val_heading_m" in history
    policy = CoordinationPolicy(result["model"])
    game = Game(sample_scenario(12, seed=1))
    policy.reset(game, np.random.default_rng(0))
    assert policy.act(game).shape == (1, 12)


def test_calibrated_sizes_play_the_annulus_beside_the_recipe_rules():
    config = replace(DaggerConfig(), sizes=((6, 2),), calibrated_sizes=((6, 1), (12, 1, 40)))
    groups = config.groups()
    assert [g.key for g in groups] == [6, "c6", "c12"]
    assert [g.rules.scenario.name for g in groups] == ["paper", "annulus", "annulus"]
    assert len({config.game_seed(r, g.key) for g in groups for r in range(3)}) == 9
    assert config.every("c12") == 40 and config.every("c6") == config.record_every
    assert config.to_json()["calibrated_sizes"] == "6:1,12:1:40"


@pytest.mark.parametrize("n", [6, 150])
def test_wide_baselines_choose_among_every_sensed_intruder(n):
    from perimeter_defense.policies.registry import make_policy, policy_spec

    game = _thinned(n, 7)
    obs = game.observation()
    pick = make_policy("random-wide")
    pick.reset(game, np.random.default_rng(0))
    targets = pick.act(game)
    bi, ni = np.nonzero(targets >= 0)
    assert bi.size and obs.sensed[bi, ni, targets[bi, ni]].all()
    assert ((targets >= 0) == (obs.sensed.any(-1) & game.defender_alive)).all()
    best = make_policy("greedy-wide").act(game)
    p = np.where(obs.sensed & game.alive_pairs(), game.payoffs(), np.inf)
    has = np.isfinite(p).any(-1)
    np.testing.assert_array_equal(best[has], np.argmin(p, -1)[has])
    assert policy_spec("greedy-wide").perception == "wide"
    assert policy_spec("random").perception == "k-hop"


def test_the_windowed_expert_is_the_expert_with_a_wide_window_and_local_with_a_narrow_one():
    from perimeter_defense.policies.expert import ExpertPolicy, window_assignment, window_mask

    game = Game(sample_scenario(60, seed=8))
    wide = window_assignment(game, 1000.0)
    np.testing.assert_array_equal(wide, ExpertPolicy().act(game))
    narrow = window_assignment(game, 1.0)
    b, i = np.nonzero(narrow >= 0)
    assert b.size and window_mask(game, 1.0)[b, i, narrow[b, i]].all()
    obs = game.observation()
    labels = label_states(game, obs, "window", window=1.0)
    f = obs.candidates.shape[-1]
    assert ((labels.label >= -1) & (labels.label <= f)).all()


def test_expert_window_is_registered_as_centralised_and_plays():
    from perimeter_defense.policies.registry import make_policy, policy_spec
    from perimeter_defense.policies.rollout import play

    assert policy_spec("expert-window").information == "state"
    result = play(sample_scenario(8, seed=1), make_policy("expert-window", window=1.5), seed=1)
    assert result.captures.shape == (1,)
    with pytest.raises(Exception, match="window"):
        make_policy("expert-window", window=0)
