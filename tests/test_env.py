"""The PettingZoo environment: PettingZoo's own API and seed tests, and behaviour checks."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402

from perimeter_defense import (  # noqa: E402
    GameConfig,
    PerimeterDefenseError,
    make_policy,
    play,
    sample_scenario,
)
from perimeter_defense.env import PerimeterDefenseEnv, env, parallel_env, raw_env  # noqa: E402

SMALL = {"n_defenders": 3, "n_intruders": 4, "t_max": 1.5}
FULL_VIEW = {"field_of_view": 2 * np.pi}


def _play_through(e: PerimeterDefenseEnv, actions_of) -> tuple[float, int]:
    """Run an episode; return the reward one agent summed and the number of steps."""
    total, steps = 0.0, 0
    while e.agents:
        _, rewards, _, _, _ = e.step(actions_of(e))
        total += next(iter(rewards.values()))
        steps += 1
    return total, steps


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_parallel_api(action_type, observation_type):
    e = parallel_env(**SMALL, action_type=action_type, observation_type=observation_type)
    parallel_api_test(e, num_cycles=200)


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_parallel_api_until_the_game_resolves(action_type):
    # intruders near the dome: captures and intrusions happen, agents leave mid-episode
    e = parallel_env(n_defenders=4, scenario="annulus", action_type=action_type)
    parallel_api_test(e, num_cycles=1000)


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_parallel_seed(action_type, observation_type):
    parallel_seed_test(
        lambda: parallel_env(**SMALL, action_type=action_type, observation_type=observation_type),
        num_cycles=100,
    )


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_aec_api(observation_type):
    api_test(env(**SMALL, observation_type=observation_type), num_cycles=100)


@pytest.mark.filterwarnings("ignore:render_mode='human'")
@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_max_cycles_and_render_tests(observation_type):
    from types import SimpleNamespace

    from pettingzoo.test import max_cycles_test, render_test

    options = {**SMALL, "observation_type": observation_type}
    module = SimpleNamespace(
        parallel_env=lambda **kw: parallel_env(**options, **kw),
        env=lambda **kw: env(**options, **kw),
    )
    max_cycles_test(module)
    short = {**options, "t_max": 0.05}
    render_test(lambda render_mode=None: env(**short, render_mode=render_mode))


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_infos_hold_numbers_and_fixed_shape_arrays(observation_type):
    e = parallel_env(n_defenders=4, scenario="annulus", observation_type=observation_type)
    _, infos = e.reset(seed=3)
    keys = None
    while e.agents:
        for agent, info in infos.items():
            keys = keys or sorted(info)
            assert sorted(info) == keys
            assert info["neighbours"].shape == (e.perception_config.n_defender_features,)
            assert info["neighbours"].dtype == np.int64
            assert all(isinstance(v, (int, float, np.ndarray)) for v in info.values())
            others = info["neighbours"][info["neighbours"] >= 0]
            assert e._index[agent] not in others
        _, _, _, _, infos = e.step(e.expert_actions())
    assert ("action_mask" in keys) == (observation_type == "flat")


def test_flat_observation_is_the_dict_in_layout_order():
    d = parallel_env(n_defenders=5, scenario="annulus")
    f = parallel_env(n_defenders=5, scenario="annulus", observation_type="flat")
    od, _ = d.reset(seed=1)
    of, infos = f.reset(seed=1)
    for _ in range(5):
        for agent in of:
            space = f.observation_space(agent)
            assert isinstance(space, gymnasium.spaces.Box) and space.contains(of[agent])
            for name, where in f.flat_layout.items():
                np.testing.assert_array_equal(of[agent][where], od[agent][name].ravel())
            np.testing.assert_array_equal(infos[agent]["action_mask"], od[agent]["action_mask"])
        actions = d.expert_actions()
        od, *_ = d.step(actions)
        of, _, _, _, infos = f.step(actions)


def test_metadata_and_names():
    e = parallel_env(n_defenders=2)
    assert e.metadata["name"] == "perimeter_defense_v0"
    assert e.metadata["render_modes"] == ["rgb_array", "human"]
    assert e.possible_agents == ["defender_0", "defender_1"]
    assert raw_env is PerimeterDefenseEnv


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_spaces_are_cached_and_contain_observations(action_type):
    e = parallel_env(**SMALL, action_type=action_type)
    obs, _ = e.reset(seed=1)
    for agent in e.possible_agents:
        assert e.observation_space(agent) is e.observation_space(agent)
        assert e.action_space(agent) is e.action_space(agent)
    for _ in range(30):
        for agent, o in obs.items():
            assert e.observation_space(agent).contains(o), agent
        actions = {a: e.action_space(a).sample() for a in e.agents}
        obs, *_ = e.step(actions)
    assert e.state_space.contains(e.state())
    assert ("action_mask" in e.observation_space("defender_0").spaces) == (
        action_type == "discrete"
    )


def test_action_mask_marks_filled_slots_and_hold():
    e = parallel_env(n_defenders=5, n_intruders=12, n_intruder_features=8)
    obs, _ = e.reset(seed=2)
    for o in obs.values():
        assert o["action_mask"].shape == (9,)
        assert o["action_mask"][-1] == 1
        np.testing.assert_array_equal(o["action_mask"][:-1], o["intruder_mask"])


def test_reset_seeds_the_scenario_and_later_resets():
    e = parallel_env(n_defenders=4)
    e.reset(seed=7)
    np.testing.assert_array_equal(e.game.defenders, sample_scenario(4, seed=7).defenders)
    first = [e.reset()[0] for _ in range(3)]
    e.reset(seed=7)
    again = [e.reset()[0] for _ in range(3)]
    for a, b in zip(first, again):
        for agent in a:
            for key in a[agent]:
                np.testing.assert_array_equal(a[agent][key], b[agent][key])


def test_environment_leaves_global_rng_alone():
    # the legacy global state is exactly what must stay untouched
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    e = parallel_env(**SMALL)
    e.reset(seed=3)
    e.reset()
    for _ in range(5):
        e.step(e.expert_actions())
    np.testing.assert_array_equal(np.random.get_state()[1], state)  # noqa: NPY002


@pytest.mark.parametrize("n, seed", [(3, 0), (6, 4), (10, 2)])
def test_expert_oracle_reproduces_play_with_full_view(n, seed):
    # With a full field of view and a slot per intruder, every expert target is a candidate,
    # so the oracle's actions are the expert's targets and the game is the same step for step.
    e = parallel_env(n_defenders=n, n_intruder_features=n, **FULL_VIEW)
    e.reset(seed=seed)
    total, _ = _play_through(e, lambda e: e.expert_actions())
    got = e.result()
    ref = play(sample_scenario(n, seed=seed), make_policy("expert"))
    np.testing.assert_array_equal(got.outcome, ref.outcome)
    np.testing.assert_array_equal(got.steps, ref.steps)
    np.testing.assert_allclose(got.defenders, ref.defenders)
    assert total == got.captures[0] - got.intrusions[0]


def test_expert_oracle_with_replanning_interval():
    e = parallel_env(n_defenders=5, n_intruder_features=5, replan_every=4, **FULL_VIEW)
    e.reset(seed=1)
    _play_through(e, lambda e: e.expert_actions())
    ref = play(sample_scenario(5, seed=1), make_policy("expert"), GameConfig(replan_every=4))
    np.testing.assert_array_equal(e.result().outcome, ref.outcome)


def test_expert_oracle_under_paper_perception_holds_on_unseen_targets():
    # The expert is centralised; with the paper's outward field of view a defender near the
    # base circle often does not sense its expert target, and the oracle can only hold. The
    # captures then fall short of the full-information expert's, but not by much.
    caught, reference = 0, 0
    for seed in range(3):
        e = parallel_env(n_defenders=6)
        e.reset(seed=seed)
        while e.agents:
            targets, actions = e.expert_targets(), e.expert_actions()
            candidates = e.game.observation().candidates[0]
            for agent, action in actions.items():
                i = int(agent.split("_")[1])
                if action == e.hold_action:
                    assert targets[agent] < 0 or targets[agent] not in candidates[i]
                else:
                    assert candidates[i, action] == targets[agent]
            e.step(actions)
        caught += int(e.result().captures[0])
        reference += int(play(sample_scenario(6, seed=seed), make_policy("expert")).captures[0])
    assert caught >= reference - 3
    assert caught > 0


def test_continuous_expert_headings_capture_like_the_expert():
    for seed in range(2):
        e = parallel_env(n_defenders=6, action_type="continuous")
        e.reset(seed=seed)
        _play_through(e, lambda e: e.expert_actions())
        ref = play(
            sample_scenario(6, seed=seed),
            make_policy("expert"),
            GameConfig(intruder_strategy="threat"),
        )
        assert abs(int(e.result().captures[0]) - int(ref.captures[0])) <= 1


def test_rewards_sum_to_captures_minus_intrusions():
    e = parallel_env(n_defenders=5, scenario="annulus", capture_reward=2.0, intrusion_penalty=0.5)
    e.reset(seed=5)
    total, _ = _play_through(e, lambda e: {a: e.action_space(a).sample() for a in e.agents})
    r = e.result()
    assert total == pytest.approx(2.0 * r.captures[0] - 0.5 * r.intrusions[0])
    assert r.captures[0] + r.intrusions[0] + r.unresolved[0] == 5


def test_captured_defenders_terminate_once_and_leave():
    e = parallel_env(n_defenders=6)
    e.reset(seed=0)
    gone: set[str] = set()
    while e.agents:
        _, rewards, terminations, truncations, _ = e.step(e.expert_actions())
        assert not gone & set(rewards)
        for agent, done in terminations.items():
            captured = not e.game.defender_alive[0, int(agent.split("_")[1])]
            assert done == (captured or not e.game.intruder_alive.any())
            if done or truncations[agent]:
                gone.add(agent)
                assert agent not in e.agents
    assert e.result().captures[0] > 0


def test_horizon_truncates():
    e = parallel_env(n_defenders=2, n_intruders=2, t_max=0.05)
    e.reset(seed=0)
    steps = 0
    while e.agents:
        _, _, terminations, truncations, _ = e.step({})
        steps += 1
    assert steps == 5
    assert all(truncations.values()) and not any(terminations.values())


def test_max_cycles_truncates():
    e = parallel_env(**SMALL, max_cycles=3)
    e.reset(seed=0)
    _, steps = _play_through(e, lambda e: {})
    assert steps == 3


def test_empty_slot_and_missing_actions_hold():
    e = parallel_env(n_defenders=2, n_intruders=1)
    e.reset(seed=0)
    before = e.game.defenders.copy()
    e.step({"defender_0": 5})  # slot 5 is empty: only one intruder exists
    np.testing.assert_array_equal(e.game.defenders, before)


@pytest.mark.parametrize(
    "actions, needle",
    [
        ({"bogus": 0}, r"unknown agent\(s\) \['bogus'\] in actions; the agents are defender_0"),
        ({"defender_0": 0, 7: 1}, r"unknown agent\(s\) \[7\]"),
        (None, "keyed by agent names; got None"),
        ([0, 1], r"keyed by agent names; got \[0, 1\]"),
        ("defender_0", "keyed by agent names; got 'defender_0'"),
    ],
    ids=["unknown-name", "int-name", "none", "list", "string"],
)
def test_step_refuses_actions_not_keyed_by_agent_names_even_when_finished(actions, needle):
    e = parallel_env(**SMALL, replan_every=50)
    e.reset(seed=0)
    with pytest.raises(PerimeterDefenseError, match=needle):
        e.step(actions)
    while e.agents:
        e.step(e.expert_actions())
    with pytest.raises(PerimeterDefenseError, match=needle):
        e.step(actions)
    e.step({"defender_0": 0})  # an agent that already left is known: ignored


def test_bad_actions_and_agents_raise():
    e = parallel_env(**SMALL)
    with pytest.raises(PerimeterDefenseError, match="reset"):
        e.step({})
    e.reset(seed=0)
    with pytest.raises(PerimeterDefenseError, match="unknown agent"):
        e.step({"attacker_0": 0})
    with pytest.raises(PerimeterDefenseError, match="lie in"):
        e.step({"defender_0": 99})
    with pytest.raises(PerimeterDefenseError, match="integer"):
        e.step({"defender_0": 0.5})
    with pytest.raises(PerimeterDefenseError, match="unknown agent"):
        e.action_space("defender_9")
    c = parallel_env(**SMALL, action_type="continuous")
    c.reset(seed=0)
    with pytest.raises(PerimeterDefenseError, match="finite"):
        c.step({"defender_0": np.array([np.nan])})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_defender": 3}, "unknown option"),
        ({"speed": 2.0}, "unknown option"),
        ({"n_defenders": -1}, "non-negative"),
        ({"n_defenders": 2.5}, "non-negative"),
        ({"action_type": "joystick"}, "action_type"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"scenario": "ring"}, "unknown scenario"),
        ({"dt": 1.0}, "too large"),
        ({"intruder_strategy": "sneaky"}, "strategy"),
        ({"hops": -1}, "hops"),
        ({"capture_reward": float("nan")}, "finite"),
        ({"radius": 0.0}, "radius"),
    ],
)
def test_constructor_rejects_bad_options(kwargs, match):
    with pytest.raises(PerimeterDefenseError, match=match):
        parallel_env(**kwargs)


def test_configuration_fields_reach_the_game():
    e = parallel_env(
        n_defenders=2,
        n_intruders=5,
        scenario="annulus",
        annulus_outer=1.5,
        intruder_speed=0.5,
        hops=1,
        n_intruder_features=4,
        radius=2.0,
    )
    e.reset(seed=0)
    assert e.game.config.intruder_speed == 0.5
    assert e.game.perception_config.hops == 1
    assert e.game.radius == 2.0
    r = np.hypot(*e.game.intruders[0].T)
    assert (r < 3.0 + 1e-9).all()
    assert e.observation_space("defender_0")["intruders"].shape == (4, 3)


def test_reset_from_a_given_scenario():
    scenario = sample_scenario(3, 2, seed=11)
    e = parallel_env(n_defenders=3, n_intruders=2)
    e.reset(seed=0, options={"scenario": scenario})
    np.testing.assert_array_equal(e.game.intruders, scenario.intruders)
    with pytest.raises(PerimeterDefenseError, match="built for"):
        e.reset(options={"scenario": sample_scenario(2, seed=0)})


@pytest.mark.parametrize("n, m", [(3, 0), (1, 1)])
def test_empty_and_single_teams(n, m):
    """No intruders, or one against one (a game without defenders is refused, as
    ``--defenders 0`` is: see the test below)."""
    e = parallel_env(n_defenders=n, n_intruders=m, t_max=0.5)
    obs, infos = e.reset(seed=0)
    assert set(obs) == set(infos) == set(e.possible_agents)
    _, steps = _play_through(e, lambda e: e.expert_actions())
    r = e.result()
    assert r.captures[0] + r.intrusions[0] + r.unresolved[0] == m
    assert steps <= 50


def test_rgb_array_render():
    e = parallel_env(**SMALL, render_mode="rgb_array")
    e.reset(seed=0)
    e.step(e.expert_actions())
    frame = e.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] >= 100 and frame.shape[1] >= 100
    assert frame.std() > 0  # something was drawn


def test_human_render_without_display_falls_back(monkeypatch):
    import matplotlib

    monkeypatch.setattr(matplotlib, "get_backend", lambda: "agg")
    e = parallel_env(**SMALL, render_mode="human")
    with pytest.warns(UserWarning, match="display"):
        e.reset(seed=0)
    e.step({})
    e.close()


BLOCK_EXTRAS = """
import sys

class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("gymnasium", "pettingzoo", "torchrl", "tensordict"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, Block())
"""


def test_the_batched_env_needs_no_extra_and_pettingzoo_names_the_extra():
    """On the base install (no gymnasium, pettingzoo or torchrl) the batched env imports and
    steps; the PettingZoo and TorchRL constructors fail in one line naming their extra."""
    import subprocess
    import sys

    code = (
        BLOCK_EXTRAS
        + """
from perimeter_defense.env import batched_env
env = batched_env(num_envs=2)
env.reset(seed=0)
print("batched ok")
from perimeter_defense.errors import MissingExtraError
for name in ("parallel_env", "torchrl_env"):
    try:
        import perimeter_defense.env as pe
        getattr(pe, name)()
    except MissingExtraError as exc:
        print(exc)
"""
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "batched ok"
    assert lines[1] == 'perimeter_defense.env.parallel_env needs gymnasium: pip install -e ".[env]"'
    assert lines[2].startswith("torchrl_env needs ") and '".[rl]"' in lines[2]


@pytest.mark.parametrize(
    "options, needle",
    [({"bogus": 1}, "'bogus'"), ({"n_defenders": 5}, "constructor"), ([1], "must be a dict")],
)
def test_reset_refuses_unknown_options(options, needle):
    e = parallel_env(**SMALL)
    with pytest.raises(PerimeterDefenseError, match=needle):
        e.reset(seed=0, options=options)
    e.reset(seed=0, options={"options": 1})  # PettingZoo's own placeholder


@pytest.mark.parametrize("seed", [-1, 1.5, "x", True])
def test_bad_seeds_are_the_projects_error(seed):
    from perimeter_defense.env import batched_env

    with pytest.raises(PerimeterDefenseError, match="seed must be a non-negative integer"):
        batched_env(num_envs=2, seed=seed)
    env = batched_env(num_envs=2)
    with pytest.raises(PerimeterDefenseError, match="seed must be a non-negative integer"):
        env.seed(seed)


def test_an_impossible_batch_is_refused_at_construction():
    from perimeter_defense.env import batched_env

    with pytest.raises(PerimeterDefenseError, match="exceeds the limit"):
        batched_env(num_envs=10**6)


def test_complex_or_boolean_continuous_actions_are_refused():
    from perimeter_defense.env import batched_env

    env = batched_env(num_envs=1, action_type="continuous", **SMALL)
    env.reset(seed=0)
    for bad in (np.full((1, 3), 0.5 + 1j), np.ones((1, 3), dtype=bool)):
        with pytest.raises(PerimeterDefenseError, match="real numbers"):
            env.step(bad)
    e = parallel_env(action_type="continuous", **SMALL)
    e.reset(seed=0)
    with pytest.raises(PerimeterDefenseError, match="one finite angle"):
        e.step({a: 0.5 + 1j for a in e.agents})


def test_an_intruder_action_count_past_its_cap_is_refused():
    with pytest.raises(PerimeterDefenseError, match="intruder_actions must lie in"):
        parallel_env(intruder_actions=10**8, **SMALL)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"n_intruder_features": 10**9}, "feature counts must be at most 1,024"),
        ({"n_intruder_features": 10**7}, "feature counts must be at most 1,024"),
        ({"n_defender_features": 10**9}, "feature counts must be at most 1,024"),
        ({"intruder_observed_defenders": 10**9}, "intruder_observed_defenders must be at most"),
        ({"num_envs": 10_000, "n_defenders": 100, "n_intruder_features": 1000}, "slots at once"),
        ({"n_defenders": 0}, "n_defenders must be at least 1"),
        ({"n_defenders": 0, "n_intruders": 0}, "n_defenders must be at least 1"),
        ({"max_cycles": 0}, "max_cycles must be at least 1"),
    ],
)
def test_observation_sizes_and_empty_games_are_refused_at_construction(options, message):
    """Counts that would end in a MemoryError at the first reset, a game without defenders and
    a game truncated before its first step are one-line refusals when the environment is
    built, whichever environment builds it."""
    import time

    from perimeter_defense.env import batched_env

    start = time.perf_counter()
    with pytest.raises(PerimeterDefenseError, match=message) as info:
        batched_env(**options)
    assert "\n" not in str(info.value)
    if "num_envs" not in options:
        with pytest.raises(PerimeterDefenseError, match=message):
            parallel_env(**options)
    assert time.perf_counter() - start < 5
