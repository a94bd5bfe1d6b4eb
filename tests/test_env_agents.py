"""Intruders as agents, the communication-graph keys and batched rendering."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from perimeter_defense import PerimeterDefenseError  # noqa: E402
from perimeter_defense.env import batched_env, parallel_env  # noqa: E402
from perimeter_defense.env.layout import intruder_headings  # noqa: E402

SMALL = {"n_defenders": 3, "scenario": "annulus", "replan_every": 5}
MODES = ["defenders", "intruders", "both"]


@pytest.mark.parametrize("agents", MODES)
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_parallel_api_in_every_mode(agents, action_type, observation_type):
    def make():
        return parallel_env(
            agents=agents, action_type=action_type, observation_type=observation_type, **SMALL
        )

    parallel_api_test(make(), num_cycles=300)
    parallel_seed_test(make)


def test_agent_names_and_zero_sum_rewards():
    e = parallel_env(agents="both", **SMALL)
    e.reset(seed=0)
    assert e.possible_agents == [f"defender_{i}" for i in range(3)] + [
        f"intruder_{j}" for j in range(3)
    ]
    assert e.action_space("intruder_0").n == 9
    seen = 0.0
    while e.agents:
        _, rewards, _, _, _ = e.step({})
        by_team = {
            team: {r for a, r in rewards.items() if a.startswith(team)}
            for team in ("defender", "intruder")
        }
        assert len(by_team["defender"]) <= 1 and len(by_team["intruder"]) <= 1
        if by_team["defender"] and by_team["intruder"]:
            assert by_team["defender"] == {-r for r in by_team["intruder"]}
        seen += sum(abs(r) for r in rewards.values())
    assert seen > 0


def test_default_keeps_the_equilibrium_intruders():
    # intruders that are not agents play the strategy; learning intruders' middle action
    # runs straight at the dome
    base = parallel_env(**SMALL, intruder_strategy="radial")
    learner = parallel_env(agents="both", **SMALL)
    base.reset(seed=3)
    learner.reset(seed=3)
    for _ in range(4):
        base.step({})
        learner.step({})
    np.testing.assert_allclose(base.game.intruders, learner.game.intruders)
    assert parallel_env(**SMALL).possible_agents == ["defender_0", "defender_1", "defender_2"]


def test_intruder_actions_name_breaching_points_on_the_reachable_arc():
    intruders = np.array([[[2.0, 0.0], [0.0, -3.0]]])
    radial = intruder_headings(intruders, 1.0, np.array([[4, 4]]), 9, True)
    np.testing.assert_allclose(radial, [[0.0, -np.pi / 2]], atol=1e-12)
    edge = intruder_headings(intruders, 1.0, np.array([[8, 0]]), 9, True)
    np.testing.assert_allclose(edge, [[np.arccos(0.5), -np.pi / 2 - np.arccos(1 / 3)]])
    turned = intruder_headings(intruders, 1.0, np.array([[0.3, 0.0]]), 9, False)
    np.testing.assert_allclose(turned, [[0.3, -np.pi / 2]])


def test_intruders_mode_plays_the_expert_defenders_and_checks_actions():
    b = batched_env(2, agents="intruders", observation_type="flat", **SMALL)
    obs = b.reset(seed=0)
    assert obs["observation"].shape[:2] == (2, 3) and obs["action_mask"].all()
    _, reward, _, _ = b.step(np.full((2, 3), 4))
    assert reward.shape == (2,)
    with pytest.raises(PerimeterDefenseError, match="lie in"):
        b.step(np.full((2, 3), 9))
    both = batched_env(2, agents="both", **SMALL)
    both.reset(seed=0)
    with pytest.raises(PerimeterDefenseError, match="both"):
        both.step(np.zeros((2, 3), dtype=np.int64))
    with pytest.raises(PerimeterDefenseError, match="agents"):
        parallel_env(agents="spectators")


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_graph_keys_equal_the_pettingzoo_infos(observation_type):
    games = 3
    b = batched_env(games, observation_type=observation_type, **SMALL)
    singles = [parallel_env(observation_type=observation_type, **SMALL) for _ in range(games)]
    obs = b.reset(seed=11)
    infos = [e.reset(seed=11 + g)[1] for g, e in enumerate(singles)]
    for _ in range(6):
        for g in range(games):
            for agent, info in infos[g].items():
                i = int(agent.split("_")[1])
                np.testing.assert_array_equal(obs["neighbours"][g, i], info["neighbours"])
                np.testing.assert_array_equal(obs["neighbour_mask"][g, i], info["neighbours"] >= 0)
        obs, *_ = b.step(np.full((games, 3), b.n_actions - 1))
        infos = [e.step({})[4] for e in singles]
    assert obs["neighbours"].dtype == np.int64 and obs["neighbour_mask"].dtype == bool


def test_batched_rgb_array_renders_the_chosen_game():
    b = batched_env(2, render_mode="rgb_array", render_game=1, **SMALL)
    b.reset(seed=0)
    frame = b.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    single = parallel_env(render_mode="rgb_array", **SMALL)
    single.reset(seed=1)  # game 1 of a batch drawn with seed 0
    np.testing.assert_array_equal(frame, single.render())
    assert b.render(game=0).shape == frame.shape
    with pytest.raises(PerimeterDefenseError, match="render_game"):
        batched_env(2, render_game=2)
    with pytest.raises(PerimeterDefenseError, match="rgb_array"):
        batched_env(2, render_mode="human")


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_observe_target_marks_the_slot_chased_last(observation_type):
    e = parallel_env(observe_target=True, observation_type=observation_type, **SMALL)
    observations, _ = e.reset(seed=0)
    first = observations["defender_0"]
    if observation_type == "flat":
        assert e.observation_space("defender_0").shape == (63 + 10,)  # one flag per slot
        mask = first[e.flat_layout["target_mask"]]
    else:
        mask = first["target_mask"]
    assert not mask.any()  # nothing chased yet
    observations, *_ = e.step({"defender_0": 0})
    obs = observations.get("defender_0")
    if obs is not None:
        target = e.engine.targets[0, 0]
        mask = (
            obs[e.flat_layout["target_mask"]] if observation_type == "flat" else obs["target_mask"]
        )
        candidates = e.engine.perception().candidates[0, 0]
        np.testing.assert_array_equal(mask, (candidates == target) & (target >= 0))
    parallel_api_test(parallel_env(observe_target=True, observation_type=observation_type, **SMALL))


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_observe_payoff_gives_each_candidate_pairs_payoff_and_aim(observation_type):
    from perimeter_defense.sim.solver import solve_pair_scipy

    e = parallel_env(observe_payoff=True, observation_type=observation_type, **SMALL)
    observations, _ = e.reset(seed=3)
    game = e.engine.game
    seen = e.engine.perception()
    checked = 0
    for agent, obs in observations.items():
        assert e.observation_space(agent).contains(obs)
        i = int(agent.split("_")[1])
        pay = (
            obs[e.flat_layout["payoffs"]].reshape(-1, 2)
            if observation_type == "flat"
            else obs["payoffs"]
        )
        for k, j in enumerate(seen.candidates[0, i]):
            if not seen.candidate_mask[0, i, k]:
                np.testing.assert_array_equal(pay[k], 0.0)
                continue
            # the slow reference: one pair at a time, by scipy's bounded minimiser
            theta, p = solve_pair_scipy(game.defenders[0, i], game.intruders[0, j], game.radius)
            assert pay[k, 0] == pytest.approx(p / game.radius, abs=1e-4)
            gap = np.angle(np.exp(1j * (pay[k, 1] - (theta - game.defenders[0, i, 0]))))
            assert abs(gap) < 1e-3
            checked += 1
    assert checked > 0
    parallel_api_test(parallel_env(observe_payoff=True, observation_type=observation_type, **SMALL))
    with pytest.raises(PerimeterDefenseError, match="observe_payoff must be a bool; got 'yes'"):
        parallel_env(observe_payoff="yes")


def test_own_rewards_credit_the_capturer_and_share_intrusions():
    team = batched_env(8, n_defenders=4, scenario="annulus", replan_every=5, seed=0)
    own = batched_env(8, n_defenders=4, scenario="annulus", replan_every=5, reward_sharing="own")
    team.reset(seed=2)
    own.reset(seed=2)
    credited = 0
    while not team.done.all():
        actions = team.expert_actions()
        before = own.game.captured_by.copy()
        _, reward, *_ = team.step(actions)
        _, same, *_ = own.step(actions)
        np.testing.assert_array_equal(reward, same)  # the group's team reward is unchanged
        np.testing.assert_array_equal(team.defender_rewards, np.repeat(reward[:, None], 4, 1))
        fresh = (own.game.captured_by >= 0) & (before < 0)
        intrusions = fresh.sum(1) - reward  # team reward = captures - intrusions (1, 1)
        for g, i in zip(*np.nonzero(np.ones((8, 4), bool))):
            mine = float((own.game.captured_by[g][fresh[g]] == i).sum())
            assert own.defender_rewards[g, i] == mine - intrusions[g]
            credited += int(mine)
    assert credited > 0
    with pytest.raises(PerimeterDefenseError, match="reward_sharing must be one of team, own"):
        batched_env(2, reward_sharing="shared")


def test_own_rewards_reach_pettingzoo_agents():
    e = parallel_env(reward_sharing="own", **SMALL)
    e.reset(seed=0)
    while e.agents:
        _, rewards, *_ = e.step(e.expert_actions())
        for agent, value in rewards.items():
            group, i = e._member[agent]
            if group == "defender":
                assert value == e.engine.defender_rewards[0, i]
