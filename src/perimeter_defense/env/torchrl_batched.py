"""The batched game as a TorchRL ``EnvBase``, batch size ``[B]``, in the style of ``VmasEnv``.

Made by :func:`perimeter_defense.env.torchrl_env` (``pip install -e ".[rl]"``). One TorchRL
env holds ``B`` games (:class:`~perimeter_defense.env.batched.BatchedEnv`); each agent group
(``defender`` of ``N`` agents and, with ``agents="intruders"`` or ``"both"``, ``intruder`` of
``M``) is one nested key. Keys of the ``defender`` group (``D``: flat observation length,
``A = N_A^f + 1``):

- ``("defender", "observation")`` ``(B, N, D)`` float32: the flat layout of
  :mod:`perimeter_defense.env.layout` (``observation_type="flat"``, the default here), or with
  ``observation_type="dict"`` the entries ``intruders``, ``intruder_mask``, ``defenders``,
  ``defender_mask`` side by side in the group;
- ``("defender", "action_mask")`` ``(B, N, A)`` bool (discrete): the legal actions, also set as
  the mask of the ``Categorical`` action spec, so ``rand_action`` and ``MaskedCategorical``
  draw legal actions only;
- ``("defender", "neighbours")`` ``(B, N, N_D^f)`` int64 and ``("defender", "neighbour_mask")``
  bool: the communication graph, each defender's neighbours by index within its game
  (``-1`` padded), the same as the PettingZoo env's ``infos[agent]["neighbours"]``;
- ``("defender", "alive")`` ``(B, N, 1)`` bool; ``state`` ``(B, 3 (N + M))`` float32 global
  state for centralised critics;
- ``("defender", "action")``: ``(B, N)`` int64 slot (discrete) or ``(B, N, 1)`` float32
  breaching angle (continuous);
- ``("defender", "reward")`` ``(B, N, 1)``: the team reward, the same for every agent
  (``reward_sharing="own"``: each defender's own captures and the team's intrusions);
- ``done``, ``terminated``, ``truncated`` ``(B, 1)``: per game. ``reset`` with a ``"_reset"``
  mask (what ``rollout(..., break_when_any_done=False)`` and collectors send) draws only the
  finished games anew; the others go on.

The ``intruder`` group has ``observation``, ``action_mask`` (discrete), ``alive``, ``action``
(``(B, M)`` breaching-point index or ``(B, M, 1)`` angle) and ``reward`` (minus the
defenders'). ``render_mode="rgb_array"`` makes :meth:`~PerimeterDefenseTorchRLEnv.render`
return the top view of game ``render_game`` as an ``(H, W, 3)`` uint8 array, which
``PixelRenderTransform`` and ``VideoRecorder`` record.

Seeding: ``set_seed(s)`` (or ``seed=s``) seeds the draws of every later reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from perimeter_defense.env.batched import BatchedEnv, check_seed
from perimeter_defense.env.layout import entry_shapes

GROUP = "defender"


class PerimeterDefenseTorchRLEnv(EnvBase):
    """``num_envs`` games as one TorchRL environment; options as :func:`parallel_env`."""

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 64,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        observation_type: str = "flat",
        **options: Any,
    ) -> None:
        self.engine = BatchedEnv(num_envs, seed=seed, observation_type=observation_type, **options)
        self.render_mode = self.engine.render_mode
        self._action_rng = np.random.default_rng(seed)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        engine = self.engine
        self.group_sizes = {"defender": engine.n_defenders, "intruder": engine.n_intruders}
        self.group_map = {
            group: [f"{group}_{i}" for i in range(self.group_sizes[group])]
            for group in engine.groups
        }
        self.n_agents = sum(len(names) for names in self.group_map.values())
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # -- specs ----------------------------------------------------------------------------
    def _make_specs(self) -> None:
        engine, device = self.engine, self.device
        b = engine.num_envs
        observation: dict[str, Any] = {}
        actions: dict[str, Any] = {}
        rewards: dict[str, Any] = {}
        for group in engine.groups:
            n = self.group_sizes[group]
            spec: dict[str, Any] = {}
            if engine.flat:
                size = engine.obs_size if group == "defender" else engine.intruder_obs_size
                spec["observation"] = Unbounded((b, n, size), dtype=torch.float32, device=device)
            else:
                shapes = (
                    entry_shapes(
                        engine.options.perception_config,
                        engine.discrete,
                        engine.observe_target,
                        engine.observe_payoff,
                    )
                    if group == "defender"
                    else engine.intruder_shapes()
                )
                for name, shape in shapes.items():
                    if name != "action_mask":
                        dtype = torch.int8 if name.endswith("_mask") else torch.float32
                        spec[name] = Unbounded((b, n, *shape), dtype=dtype, device=device)
            n_actions = engine.n_actions if group == "defender" else engine.intruder_n_actions
            if engine.discrete:
                spec["action_mask"] = Binary(
                    n=n_actions, shape=(b, n, n_actions), device=device, dtype=torch.bool
                )
            spec["alive"] = Binary(n=1, shape=(b, n, 1), device=device, dtype=torch.bool)
            if group == "defender":
                fd = engine.options.perception_config.n_defender_features
                spec["neighbours"] = Bounded(
                    -1, max(n - 1, 0), (b, n, fd), dtype=torch.int64, device=device
                )
                spec["neighbour_mask"] = Binary(
                    n=fd, shape=(b, n, fd), device=device, dtype=torch.bool
                )
            observation[group] = Composite(spec, shape=(b, n), device=device)
            if engine.discrete:
                action = Categorical(n_actions, (b, n), device=device, dtype=torch.int64)
            else:
                action = Bounded(-np.pi, np.pi, (b, n, 1), device=device, dtype=torch.float32)
            actions[group] = Composite({"action": action}, shape=(b, n), device=device)
            rewards[group] = Composite(
                {"reward": Unbounded((b, n, 1), dtype=torch.float32, device=device)},
                shape=(b, n),
                device=device,
            )
        state_size = 3 * (engine.n_defenders + engine.n_intruders)
        observation["state"] = Unbounded((b, state_size), dtype=torch.float32, device=device)
        self.observation_spec = Composite(observation, shape=(b,), device=device)
        self.action_spec = Composite(actions, shape=(b,), device=device)
        self.reward_spec = Composite(rewards, shape=(b,), device=device)
        flag = Categorical(2, (b, 1), device=device, dtype=torch.bool)
        self.done_spec = Composite(
            {"done": flag, "terminated": flag.clone(), "truncated": flag.clone()},
            shape=(b,),
            device=device,
        )

    # -- EnvBase --------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        check_seed(seed)
        self.engine.seed(seed)
        self._action_rng = np.random.default_rng(seed)

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """A uniformly drawn legal action for every agent (drawn with NumPy, seeded by
        ``set_seed``; TorchRL's masked spec sampling does the same, several times slower)."""
        if not self.engine.discrete or self.engine._game is None:
            return super().rand_action(tensordict)
        if tensordict is None:
            tensordict = TensorDict(batch_size=self.batch_size, device=self.device)
        actions = self.engine.random_actions(self._action_rng)
        if not isinstance(actions, dict):
            actions = {self.engine.groups[0]: actions}
        for group, value in actions.items():
            tensordict.set((group, "action"), torch.from_numpy(value).to(self.device))
        return tensordict

    def render(self, mode: str = "rgb_array", game: int | None = None) -> np.ndarray | None:
        """Top view of game ``game`` (default ``render_game``) as an ``(H, W, 3)`` uint8 array.

        Needs ``render_mode="rgb_array"``; ``mode`` is accepted for BenchMARL and TorchRL's
        ``PixelRenderTransform(mode="rgb_array")``.
        """
        return self.engine.render(game)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        which = None
        if tensordict is not None:
            for key in ("_reset", *((group, "_reset") for group in self.engine.groups)):
                if key in tensordict.keys(True, True):
                    part = tensordict.get(key).reshape(self.engine.num_envs, -1).any(-1)
                    which = part if which is None else which | part
        if which is None or self.engine._game is None:
            obs = self.engine.reset()
        else:
            obs = self.engine.reset_games(which.cpu().numpy())
        return self._output(obs, None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = {
            group: tensordict.get((group, "action")).detach().cpu().numpy()
            for group in self.engine.groups
        }
        obs, reward, _, _ = self.engine.step(actions)
        return self._output(obs, reward)

    def _output(self, obs: Any, reward: Any) -> TensorDictBase:
        engine, device = self.engine, self.device
        b = engine.num_envs
        if len(engine.groups) == 1:
            obs = {engine.groups[0]: obs}
            reward = None if reward is None else {engine.groups[0]: reward}
        out: dict[str, Any] = {}
        for group, arrays in obs.items():
            n = self.group_sizes[group]
            values: dict[str, torch.Tensor] = {
                name: torch.from_numpy(np.ascontiguousarray(value)).to(device)
                for name, value in arrays.items()
                if name != "alive"
            }
            values["alive"] = torch.from_numpy(arrays["alive"][..., None].copy()).to(device)
            if reward is not None:
                if group == "defender":  # the team's, or each one's own (reward_sharing)
                    own = engine.defender_rewards[..., None].astype(np.float32)
                    values["reward"] = torch.from_numpy(own).to(device)
                else:
                    team = torch.as_tensor(reward[group], dtype=torch.float32, device=device)
                    values["reward"] = team.view(b, 1, 1).expand(b, n, 1).clone()
            if engine.discrete:
                self.action_spec[group, "action"].update_mask(values["action_mask"])
            out[group] = TensorDict(values, batch_size=(b, n), device=device)
        terminated = torch.from_numpy(engine.terminated[:, None].copy()).to(device)
        truncated = torch.from_numpy(engine.truncated[:, None].copy()).to(device)
        out["state"] = torch.from_numpy(engine.state()).to(device)
        out["done"] = terminated | truncated
        out["terminated"] = terminated
        out["truncated"] = truncated
        return TensorDict(out, batch_size=(b,), device=device)
