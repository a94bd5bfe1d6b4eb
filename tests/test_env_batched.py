"""The NumPy batched environment: agrees with the PettingZoo env game for game, partial resets."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from conftest import game_rows  # noqa: E402
from perimeter_defense import PerimeterDefenseError  # noqa: E402
from perimeter_defense.env import batched_env, parallel_env  # noqa: E402
from perimeter_defense.sim.game import Game  # noqa: E402

OPTIONS = {"n_defenders": 4, "scenario": "annulus", "replan_every": 3}


def _slots(obs: dict, agents: list[str], rng: np.random.Generator) -> dict[str, int]:
    return {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in agents}


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_each_game_is_the_parallel_env_game_of_its_seed(observation_type):
    games = 3
    b = batched_env(games, observation_type=observation_type, **OPTIONS)
    singles = [parallel_env(observation_type=observation_type, **OPTIONS) for _ in range(games)]
    batch_obs = b.reset(seed=7)
    obs = [e.reset(seed=7 + g)[0] for g, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    returns, batch_returns = np.zeros(games), np.zeros(games)
    while not b.done.all():
        actions = np.full((games, b.n_defenders), b.n_actions - 1)
        for g, e in enumerate(singles):
            for i, agent in enumerate(e.possible_agents):
                if agent in e.agents:
                    if observation_type == "flat":
                        flat = batch_obs["observation"][g, i]
                        np.testing.assert_array_equal(flat, obs[g][agent])
                    else:
                        for name, value in obs[g][agent].items():
                            np.testing.assert_array_equal(batch_obs[name][g, i], value)
            if e.agents:
                act = _slots(
                    {
                        a: {"action_mask": batch_obs["action_mask"][g, i]}
                        for i, a in enumerate(e.possible_agents)
                    },
                    e.agents,
                    rng,
                )
                for agent, k in act.items():
                    actions[g, e._index[agent]] = k
                obs[g], rewards, *_ = e.step(act)
                returns[g] += next(iter(rewards.values()))
        batch_obs, reward, terminated, truncated = b.step(actions)
        batch_returns += reward
        for g, e in enumerate(singles):
            assert (not e.agents) == bool(terminated[g] or truncated[g])
    np.testing.assert_allclose(batch_returns, returns)
    for g, e in enumerate(singles):
        assert int(b.captures()[g]) == int(e.result().captures[0])


def test_partial_reset_draws_only_the_chosen_games():
    b = batched_env(4, seed=1, **OPTIONS)
    b.reset(seed=1)
    for _ in range(3):
        b.step(b.random_actions(np.random.default_rng(0)))
    before = (b.game.defenders.copy(), b.game.intruders.copy(), b.game.time.copy())
    which = np.array([True, False, True, False])
    b.reset_games(which)
    assert np.all(b.game.time[which] == 0) and np.all(b.game.time[~which] == before[2][~which])
    np.testing.assert_array_equal(b.game.defenders[~which], before[0][~which])
    np.testing.assert_array_equal(b.game.intruders[~which], before[1][~which])
    assert not np.allclose(b.game.intruders[which], before[1][which])
    assert b.game.defender_alive[which].all() and (b.cycles[which] == 0).all()


def test_finished_games_stand_still_until_reset():
    b = batched_env(3, max_cycles=2, **OPTIONS)
    b.reset(seed=0)
    rng = np.random.default_rng(0)
    b.step(b.random_actions(rng))
    _, _, terminated, truncated = b.step(b.random_actions(rng))
    assert truncated.all() and not terminated.any()
    frozen = (b.game.defenders.copy(), b.game.time.copy())
    _, reward, _, truncated = b.step(b.random_actions(rng))
    assert truncated.all() and np.all(reward == 0)
    np.testing.assert_array_equal(b.game.defenders, frozen[0])
    np.testing.assert_array_equal(b.game.time, frozen[1])


def test_seeding_reproduces_and_random_actions_are_legal():
    runs = []
    for _ in range(2):
        b = batched_env(5, seed=3, **OPTIONS)
        b.reset()
        rng = np.random.default_rng(1)
        total = 0.0
        for _ in range(20):
            actions = b.random_actions(rng)
            mask = b.observation()["action_mask"]
            assert np.take_along_axis(mask, actions[..., None], -1).all()
            _, reward, terminated, truncated = b.step(actions)
            total += reward.sum()
            b.reset_games(terminated | truncated)
        runs.append((total, b.game.intruders.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_views_and_continuous_actions():
    b = batched_env(2, action_type="continuous", **OPTIONS)
    obs = b.reset(seed=0)
    assert "action_mask" not in obs and obs["alive"].shape == (2, 4)
    assert b.state().shape == (2, 3 * (4 + 4)) and b.neighbours().shape == (2, 4, 3)
    _, reward, _, _ = b.step(np.zeros((2, 4, 1), dtype=np.float32))
    assert reward.shape == (2,)
    with pytest.raises(PerimeterDefenseError, match="finite"):
        b.step(np.full((2, 4), np.nan))
    assert b.expert_actions().shape == (2, 4, 1)  # breaching angles of the expert's pairs


def test_expert_actions_catch_intruders():
    b = batched_env(4, n_defenders=5, scenario="annulus", replan_every=5)
    b.reset(seed=0)
    while not b.done.all():
        b.step(b.expert_actions())
    assert b.captures().sum() > 0


def test_bad_arguments_raise():
    with pytest.raises(PerimeterDefenseError, match="num_envs"):
        batched_env(0)
    with pytest.raises(PerimeterDefenseError, match="unknown option"):
        batched_env(2, colour="red")
    with pytest.raises(PerimeterDefenseError, match="observation_type"):
        batched_env(2, observation_type="image")
    b = batched_env(2, **OPTIONS)
    with pytest.raises(PerimeterDefenseError, match="reset"):
        b.step(np.zeros((2, 4), dtype=np.int64))
    b.reset(seed=0)
    with pytest.raises(PerimeterDefenseError, match="shape"):
        b.step(np.zeros((3, 4), dtype=np.int64))
    with pytest.raises(PerimeterDefenseError, match="lie in"):
        b.step(np.full((2, 4), 99))


def check_partial_reset(env, reset) -> None:
    """After ``reset()`` draws game 0 of the batched engine ``env`` anew, every row of game 0
    is that of a game built from the scenario it drew, and game 1 is untouched."""
    for _ in range(3):
        env.step(env.expert_actions())
    assert env.game.vehicles.error_sum.all() and env.game.steps.all()
    env.game.payoffs()  # cached at the old state
    drawn = []
    draw = env._scenario
    env._scenario = lambda first, k: drawn.append(draw(first, k)) or drawn[-1]
    before = {name: value.copy() for name, value in game_rows(env.game).items()}
    reset()
    (scenario,) = drawn
    fresh = Game(scenario, env.game.config, env.game.perception_config)
    after, want = game_rows(env.game), game_rows(fresh)
    assert after.keys() == want.keys() and "vehicles.state" in after
    for name, rows in after.items():
        np.testing.assert_array_equal(rows[0], want[name][0], err_msg=name)
        np.testing.assert_array_equal(rows[1], before[name][1], err_msg=name)
    np.testing.assert_array_equal(env.game.payoffs()[0], fresh.payoffs()[0])


QUADROTORS = {"n_defenders": 3, "defender_dynamics": "quadrotor", "replan_every": 10}


def test_a_partial_reset_leaves_a_fresh_game_and_the_other_untouched():
    pytest.importorskip("rotorpy")
    env = batched_env(2, seed=0, **QUADROTORS)
    env.reset(seed=0)
    check_partial_reset(env, lambda: env.reset_games(np.array([True, False])))


@pytest.mark.parametrize(
    "mask",
    [[0, 1], np.array([0, 1]), [np.nan, False], ["False", True], np.array([True, False, True])]
    + [[True], "TF", None, np.array([[True], [False]])],
    ids=["ints", "int-array", "nan", "strings", "too-long", "too-short", "text", "none", "2-d"],
)
def test_reset_games_takes_only_one_bool_per_game(mask):
    env = batched_env(2, **OPTIONS)
    env.reset(seed=0)
    before = env.game.intruders.copy()
    with pytest.raises(PerimeterDefenseError, match=r"boolean array of length 2.*; got "):
        env.reset_games(mask)
    np.testing.assert_array_equal(env.game.intruders, before)
    env.reset_games([np.True_, False])  # real bools, NumPy's too
    assert not np.array_equal(env.game.intruders[0], before[0])
    np.testing.assert_array_equal(env.game.intruders[1], before[1])


@pytest.mark.parametrize("option", [{"t_max": 1e9}, {"dt": 1e-7}])
def test_a_game_too_long_to_play_is_refused_when_the_environment_is_made(option):
    from perimeter_defense.env import batched_env

    with pytest.raises(PerimeterDefenseError, match="over the limit of"):
        batched_env(n_defenders=3, num_envs=2, **option)
