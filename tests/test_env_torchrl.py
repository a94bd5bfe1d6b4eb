"""The TorchRL-native batched environment and TorchRL's own PettingZoo wrapper."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl", reason="torchrl is not installed (the `rl` extra)")
pytest.importorskip("pettingzoo")

from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from perimeter_defense.env import parallel_env, torchrl_env  # noqa: E402
from test_env_batched import QUADROTORS, check_partial_reset  # noqa: E402

SMALL = {"n_defenders": 3, "scenario": "annulus", "replan_every": 5}


@pytest.mark.parametrize(
    "options",
    [{}, {"observation_type": "dict"}, {"action_type": "continuous"}],
    ids=["flat", "dict", "continuous"],
)
def test_specs_and_a_rollout_across_finished_games(options):
    env = torchrl_env(num_envs=4, seed=0, **SMALL, **options)
    assert env.batch_size == torch.Size([4]) and env.group_map["defender"][0] == "defender_0"
    check_env_specs(env)
    td = env.rollout(200, break_when_any_done=False)
    assert td.batch_size == torch.Size([4, 200])
    assert td["next", "done"].any(), "some games should finish and be drawn anew"
    reward = td["next", "defender", "reward"]
    assert reward.shape == (4, 200, 3, 1)
    torch.testing.assert_close(reward, reward[..., :1, :].expand_as(reward))  # team reward
    if "action_type" not in options:
        taken = td["defender", "action"]
        mask = td["defender", "action_mask"]
        assert mask.gather(-1, taken[..., None]).all(), "random actions must be legal"


def test_partial_reset_keeps_running_games():
    env = torchrl_env(num_envs=3, seed=0, **SMALL)
    td = env.reset()
    td = env.rand_action(td)
    td = env.step(td)["next"]
    state = td["state"].clone()
    td["_reset"] = torch.tensor([[True], [False], [False]])
    out = env.reset(td)
    torch.testing.assert_close(out["state"][1:], state[1:])
    assert not torch.equal(out["state"][0], state[0])


def test_a_reset_mask_leaves_a_fresh_game_and_the_other_untouched():
    pytest.importorskip("rotorpy")
    env = torchrl_env(num_envs=2, seed=0, **QUADROTORS)
    env.reset()
    mask = TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2])
    check_partial_reset(env.engine, lambda: env.reset(mask))


def test_seeding_reproduces_rollouts():
    rollouts = []
    for _ in range(2):
        env = torchrl_env(num_envs=2, **SMALL)
        env.set_seed(5)
        torch.manual_seed(0)
        rollouts.append(env.rollout(30, break_when_any_done=False))
    torch.testing.assert_close(rollouts[0]["next", "state"], rollouts[1]["next", "state"])


@pytest.mark.parametrize("observation_type", ["dict", "flat"])
def test_torchrl_pettingzoo_wrapper(observation_type):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(parallel_env(**SMALL, observation_type=observation_type), use_mask=True)
    check_env_specs(env)
    td = env.rollout(50)
    assert td["defender", "action_mask"].shape[-1] == 11
    assert td["defender", "info", "neighbours"].shape[-1] == 3


def _example(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["--agents", "both"],
        ["--actor", "mlp"],
        ["--observe-payoff", "--observe-target", "--explore", "consistent"],
    ],
)
def test_quick_mappo_example_trains(tmp_path, extra):
    module = _example("mappo_torchrl")
    threads = torch.get_num_threads()
    try:
        log = module.main(["--quick", "--out", str(tmp_path), *extra])
    finally:
        torch.set_num_threads(threads)
    assert 0.0 <= log["learned"]["fraction_caught"] <= 1.0
    assert len(log["per_game"]["learned"]) == len(log["per_game"]["random"]) == 4
    assert log["curve"] and (
        "--agents" not in extra or "fraction_caught_vs_learned" in log["curve"][0]
    )
    assert (tmp_path / "curve.png").exists() and (tmp_path / "log.json").exists()
    assert np.isfinite(log["train_seconds"])
    saved = module.main(
        ["--quick", "--out", str(tmp_path), "--evaluate", str(tmp_path / "actor.pt"), *extra]
    )
    assert len(saved["consistent"]["per_game"]) == 4 and (tmp_path / "eval.json").exists()


def test_graph_actor_uses_the_neighbours():
    module = _example("gnn_actor")
    from perimeter_defense.env import flat_layout
    from perimeter_defense.sim.perception import PerceptionConfig

    torch.manual_seed(0)
    actor = module.GraphActor(flat_layout(PerceptionConfig(), True), width=8, rounds=2)
    env = torchrl_env(num_envs=2, seed=0, n_defenders=10)
    td = env.reset()
    args = [td["defender", k] for k in ("observation", "neighbours", "neighbour_mask")]
    logits = actor(*args)
    assert logits.shape == (2, 10, 11)
    alone = actor(args[0], torch.full_like(args[1], -1), torch.zeros_like(args[2]))
    has = args[2].any(-1)
    assert has.any(), "some defender should have a neighbour"
    assert not torch.allclose(logits[has], alone[has])
    torch.testing.assert_close(logits[~has], alone[~has])


@pytest.mark.parametrize("agents", ["intruders", "both"])
def test_agent_groups_and_graph_keys(agents):
    env = torchrl_env(num_envs=2, seed=0, agents=agents, **SMALL)
    check_env_specs(env)
    groups = {"intruders": {"intruder"}, "both": {"defender", "intruder"}}[agents]
    assert set(env.group_map) == groups
    td = env.rollout(40, break_when_any_done=False)
    if "defender" in groups:
        reward = td["next", "defender", "reward"]
        torch.testing.assert_close(td["next", "intruder", "reward"], -reward)
    assert td["next", "intruder", "observation"].shape[:3] == (2, 40, 3)


def test_graph_keys_match_the_engine():
    env = torchrl_env(num_envs=3, seed=0, **SMALL)
    td = env.reset()
    neighbours = td["defender", "neighbours"]
    assert neighbours.dtype == torch.int64 and neighbours.shape == (3, 3, 3)
    np.testing.assert_array_equal(neighbours.numpy(), env.engine.neighbours())
    torch.testing.assert_close(td["defender", "neighbour_mask"], neighbours >= 0)


def test_video_recorder_writes_frames_of_the_chosen_game(tmp_path):
    from torchrl.envs import TransformedEnv
    from torchrl.record import PixelRenderTransform, VideoRecorder
    from torchrl.record.loggers.csv import CSVLogger

    logger = CSVLogger("video", log_dir=str(tmp_path), video_format="pt")
    env = TransformedEnv(
        torchrl_env(num_envs=2, seed=0, render_mode="rgb_array", render_game=1, **SMALL),
        PixelRenderTransform(mode="rgb_array"),
    )
    env.append_transform(VideoRecorder(logger=logger, tag="game", skip=1))
    env.rollout(4, break_when_any_done=False)
    env.transform[-1].dump()
    videos = list(tmp_path.rglob("*.pt"))
    assert videos, "the recorder wrote no video"
    frames = torch.load(videos[0])
    # one frame per reset and step, channels first, of the game's top view
    assert frames.shape[-3] == 3 and frames.shape[-4] >= 4
    expected = env.base_env.engine.render(1)
    assert tuple(frames.shape[-2:]) == expected.shape[:2]


@pytest.mark.parametrize("seed", [-1, 1.5, "x"])
def test_torchrl_bad_seeds_are_the_projects_error(seed):
    from perimeter_defense.errors import PerimeterDefenseError

    with pytest.raises(PerimeterDefenseError, match="seed must be a non-negative integer"):
        torchrl_env(num_envs=2, seed=seed, **SMALL)
    env = torchrl_env(num_envs=2, **SMALL)
    with pytest.raises(PerimeterDefenseError, match="seed must be a non-negative integer"):
        env.set_seed(seed)


def test_torchrl_refuses_an_impossible_batch_before_building_it():
    from perimeter_defense.errors import PerimeterDefenseError

    with pytest.raises(PerimeterDefenseError, match="exceeds the limit"):
        torchrl_env(num_envs=10**6)


def test_consistent_explorer_samples_the_softmax_with_noise_fixed_per_episode():
    module = _example("mappo_torchrl")
    from perimeter_defense.env import flat_layout
    from perimeter_defense.sim.perception import PerceptionConfig

    torch.manual_seed(0)
    net = _example("gnn_actor").GraphActor(flat_layout(PerceptionConfig(), True), 8, 1)
    env = torchrl_env(num_envs=3, seed=0, n_defenders=5)
    td = env.reset()
    explorer = module.ConsistentExplorer(net, env.engine, seed=0)
    keys = [td["defender", k] for k in ("observation", "neighbours", "neighbour_mask")]
    mask = td["defender", "action_mask"]
    action, log_prob = explorer(*keys, mask)
    assert mask.gather(-1, action.unsqueeze(-1)).all()  # only legal actions
    logits = net(*keys).masked_fill(~mask.bool(), -torch.inf)
    expected = torch.distributions.Categorical(logits=logits).log_prob(action)
    torch.testing.assert_close(log_prob, expected)
    again, _ = explorer(*keys, mask)  # same episode, same state: the same draw
    torch.testing.assert_close(again, action)
    drawn = []
    for _ in range(5):  # every game starts a new episode: new keys
        explorer.cycles[:] = 1
        drawn.append(explorer(*keys, mask)[0])
    assert any(not torch.equal(d, action) for d in drawn)


def test_own_rewards_are_each_defenders_in_the_tensordict():
    env = torchrl_env(num_envs=8, seed=0, n_defenders=4, reward_sharing="own", replan_every=5)
    td = env.reset()
    seen = False
    for _ in range(400):
        td.set(("defender", "action"), torch.from_numpy(env.engine.expert_actions()))
        td = env.step(td)
        got = td["next", "defender", "reward"].squeeze(-1).numpy()
        np.testing.assert_array_equal(got, env.engine.defender_rewards.astype(np.float32))
        seen |= bool((got != got[:, :1]).any())  # the capturer's differs from its teammates'
        td = td["next"]
        if env.engine.done.all():
            break
    assert seen
