"""A PettingZoo ``ParallelEnv`` of the N-vs-M game, for multi-agent learning stacks.

The environment is a view of :class:`~perimeter_defense.env.batched.BatchedEnv` with one game
(``B = 1``): actions, rewards, terminations and observations are the batched engine's, turned
into per-agent dictionaries. By default the defenders are the agents,
``defender_0 ... defender_{N-1}``, and the intruders follow their strategy from
:class:`~perimeter_defense.sim.game.GameConfig`. ``agents="intruders"`` makes the intruders
the agents, ``intruder_0 ... intruder_{M-1}`` (the defenders then play ``defender_policy``,
the expert by default); ``agents="both"`` makes both teams agents (self-play). An intruder
acts by naming its breaching point: ``Discrete(intruder_actions)`` points evenly spread over
the arc it reaches in a straight line, or ``Box(-pi, pi, (1,))`` a breaching angle relative
to its own azimuth; it observes its ``r / R`` and its nearest defenders
(:mod:`perimeter_defense.env.layout`). Its reward is minus the defenders' team reward; it
terminates when captured or when it reaches the dome. A live intruder missing from
``actions`` runs to the middle breaching point (straight at the dome).

Actions:
    ``action_type="discrete"`` (default): ``Discrete(N_A^f + 1)``. Action ``k < N_A^f`` chases
    the intruder in candidate slot ``k`` of the defender's perception (slots are numbered
    clockwise, as in :func:`~perimeter_defense.sim.perception.observe`); action ``N_A^f`` holds.
    An empty slot also holds; the observation's ``action_mask`` marks the slots that are not
    empty (hold is always allowed).

    ``action_type="continuous"``: ``Box(-pi, pi, (1,))``, a breaching angle ``theta``
    relative to the defender's own azimuth (the convention of
    :mod:`perimeter_defense.sim.geometry`).
    The defender moves by ``v_D dt`` along the great circle toward the base point at
    azimuth ``psi_D + theta``, fixed when the action is taken. Within a step the intruders
    move first (against the defenders' positions at the start of the step, as in the
    discrete game), then the defenders; captures and intrusions are checked after the
    intruders' move, so a defender's move counts toward a capture from the next step on.
    As no defender declares a target, ``matched`` intruders play against their most
    threatening defender (the matched rule for an unassigned intruder).

Observations, ``observation_type="dict"`` (default; a ``Dict`` per agent, ``float32``
features, ``int8`` masks):
    ``intruders`` ``(N_A^f, 3)``: ``[wrap(psi_A - psi_D), phi_D, r / R]`` per candidate slot.
    ``intruder_mask`` ``(N_A^f,)``: slot holds an intruder.
    ``defenders`` ``(N_D^f, 3)``: relative 3-D position of each neighbour over ``r_c``.
    ``defender_mask`` ``(N_D^f,)``: neighbour slot holds a defender.
    ``action_mask`` ``(N_A^f + 1,)``: discrete variant only.

    ``observation_type="flat"``: one ``float32`` ``Box`` per agent, the same entries
    concatenated in that order (:mod:`perimeter_defense.env.layout`, :attr:`flat_layout`);
    the discrete variant's action mask is also ``infos[agent]["action_mask"]``, where
    TorchRL's ``PettingZooWrapper(use_mask=True)`` reads it.

Rewards: a team reward, the same for every agent: ``capture_reward`` per capture minus
``intrusion_penalty`` per intrusion during the step (``reward_sharing="own"``: a defender
gets ``capture_reward`` for its own capture only, and the team's intrusion penalty). A
captured defender is terminated once and leaves ``agents``; when no intruder is left every
agent terminates; at the horizon ``t_max`` the rest are truncated. One environment step is
``replan_every`` game steps, cut short by any capture or intrusion, exactly as
:func:`~perimeter_defense.policies.rollout.play` replans.

Infos hold numbers and fixed-shape arrays only: each agent's communication ``neighbours``
(``(N_D^f,)`` int64 agent indices, ``-1`` padded; agent ``k`` is ``defender_k``), its current
``target`` (intruder index, ``-1``), the game ``time``, and ``action_mask`` (flat discrete
variant). :meth:`PerimeterDefenseEnv.state` is the
global state for centralised critics. :meth:`PerimeterDefenseEnv.expert_actions` is the
centralised expert as an action oracle for imitation learning. ``render_mode="rgb_array"``
returns the top view of :func:`~perimeter_defense.plotting.plot_top_view` as an
``(H, W, 3)`` uint8 array; ``"human"`` shows it in a matplotlib window, and only warns when
there is no display.

Example::

    from perimeter_defense.env import parallel_env

    env = parallel_env(n_defenders=10)
    observations, infos = env.reset(seed=0)
    while env.agents:
        actions = env.expert_actions()  # or a policy's, masked by obs["action_mask"]
        observations, rewards, terminations, truncations, infos = env.step(actions)
    print(env.result().summary())
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils import parallel_to_aec

from perimeter_defense.env.batched import BatchedEnv, top_view_frame
from perimeter_defense.env.layout import (
    entry_shapes,
    flat_bounds,
    flat_layout,
    intruder_flat_bounds,
)
from perimeter_defense.env.options import RENDER_MODES
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.reading import shorten
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.perception import PerceptionConfig
from perimeter_defense.sim.scenarios import Scenario, ScenarioConfig


class PerimeterDefenseEnv(ParallelEnv):
    """The N-vs-M perimeter-defense game with the defenders (or intruders) as PettingZoo agents.

    Args:
        n_defenders: N.
        n_intruders: M (default: N).
        scenario: scenario family name (``paper`` or ``annulus``) or a :class:`ScenarioConfig`
            (default: the preset's, ``paper`` without one).
        preset: named scenario and game settings (``perimeter_defense.sim.presets``) that the
            other options override.
        radius: dome radius (default ``sqrt(N / N_def)``).
        action_type: ``discrete`` (candidate slot or hold) or ``continuous`` (heading).
        capture_reward: team reward per capture.
        intrusion_penalty: team penalty per intrusion.
        render_mode: ``None``, ``rgb_array`` or ``human``.
        max_cycles: truncate after this many environment steps (default: only ``t_max``).
        agents: ``defenders`` (default), ``intruders`` or ``both``.
        defender_policy: registered policy name (or a ``Policy``) the defenders play when
            they are not agents (default ``expert``).
        intruder_actions: discrete intruder actions (breaching points over the reachable arc).
        intruder_observed_defenders: nearest defenders in an intruder's observation.
        game_config: rules; single fields may also be given by name (``dt=...``).
        perception_config: sensing; single fields may also be given by name (``hops=...``).
        **kwargs: fields of :class:`GameConfig`, :class:`PerceptionConfig` and
            :class:`ScenarioConfig` by name. Anything else raises :class:`PerimeterDefenseError`.
    """

    metadata: dict[str, Any] = {
        "name": "perimeter_defense_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_defenders: int = 10,
        n_intruders: int | None = None,
        scenario: str | ScenarioConfig | None = None,
        radius: float | None = None,
        action_type: str = "discrete",
        observation_type: str = "dict",
        capture_reward: float = 1.0,
        intrusion_penalty: float = 1.0,
        render_mode: str | None = None,
        max_cycles: int | None = None,
        game_config: GameConfig | None = None,
        perception_config: PerceptionConfig | None = None,
        defender_policy: str | Policy = "expert",
        **kwargs: Any,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise PerimeterDefenseError(
                f"unknown render_mode {render_mode!r}; choose one of {', '.join(RENDER_MODES)}"
            )
        if kwargs.get("render_game", 0) != 0:
            raise PerimeterDefenseError("a PettingZoo environment holds one game: render_game 0")
        self.engine = BatchedEnv(
            1,
            defender_policy=defender_policy,
            n_defenders=n_defenders,
            n_intruders=n_intruders,
            scenario=scenario,
            radius=radius,
            action_type=action_type,
            observation_type=observation_type,
            capture_reward=capture_reward,
            intrusion_penalty=intrusion_penalty,
            render_mode=None if render_mode == "human" else render_mode,
            max_cycles=max_cycles,
            game_config=game_config,
            perception_config=perception_config,
            **kwargs,
        )
        options = self.engine.options
        self.options = options
        self.n_defenders = options.n_defenders
        self.n_intruders = options.n_intruders
        self.scenario_config = options.scenario_config
        self.game_config = options.game_config
        self.perception_config = options.perception_config
        self.radius = options.radius
        self.action_type = options.action_type
        self.observation_type = options.observation_type
        self.capture_reward = options.capture_reward
        self.intrusion_penalty = options.intrusion_penalty
        self.render_mode = render_mode
        self.max_cycles = options.max_cycles
        self.groups = options.groups

        names: list[str] = []
        self._member: dict[str, tuple[str, int]] = {}
        for group, size in (("defender", self.n_defenders), ("intruder", self.n_intruders)):
            if group in self.groups:
                for i in range(size):
                    names.append(f"{group}_{i}")
                    self._member[names[-1]] = (group, i)
        self.possible_agents = names
        self.agents: list[str] = []
        self._index = {name: i for name, (_, i) in self._member.items()}
        self._started = False
        self._window: Any = None
        self._warned_display = False
        # one space object per agent, so seeding an agent's space sticks
        self._observation_spaces: dict[str, gymnasium.Space] = {}
        self._action_spaces: dict[str, gymnasium.Space] = {}
        self._state_space: gymnasium.spaces.Box | None = None

    # -- spaces ---------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.Space:
        """``Dict`` (or flat ``Box``) observation space of ``agent``, the same object each call."""
        self._check_agent(agent)
        if agent not in self._observation_spaces:
            self._observation_spaces[agent] = self._make_observation_space(self._member[agent][0])
        return self._observation_spaces[agent]

    def _make_observation_space(self, group: str) -> gymnasium.Space:
        discrete = self.action_type == "discrete"
        if group == "intruder":
            k = self.options.intruder_observed_defenders
            low, high = intruder_flat_bounds(k, self.engine.intruder_n_actions, discrete)
            if self.observation_type == "flat":
                return gymnasium.spaces.Box(low, high, dtype=np.float32)
            box: dict[str, gymnasium.Space] = {
                "position": gymnasium.spaces.Box(0.0, np.inf, (1,), dtype=np.float32),
                "defenders": gymnasium.spaces.Box(
                    low[1 : 1 + 3 * k].reshape(k, 3),
                    high[1 : 1 + 3 * k].reshape(k, 3),
                    dtype=np.float32,
                ),
            }
            for name, shape in self.engine.intruder_shapes().items():
                if name not in box:
                    box[name] = gymnasium.spaces.MultiBinary(shape[0])
            return gymnasium.spaces.Dict({n: box[n] for n in self.engine.intruder_shapes()})
        if self.observation_type == "flat":
            low, high = flat_bounds(self.perception_config, discrete, *self._extras)
            return gymnasium.spaces.Box(low, high, dtype=np.float32)
        shapes = entry_shapes(self.perception_config, discrete, *self._extras)
        fa = self.perception_config.n_intruder_features
        low = np.tile(np.array([-np.pi, 0.0, 0.0], dtype=np.float32), (fa, 1))
        high = np.tile(np.array([np.pi, np.pi / 2, np.inf], dtype=np.float32), (fa, 1))
        spaces: dict[str, gymnasium.Space] = {
            "intruders": gymnasium.spaces.Box(low, high, dtype=np.float32),
            "defenders": gymnasium.spaces.Box(-1.0, 1.0, shapes["defenders"], dtype=np.float32),
        }
        if "payoffs" in shapes:
            flat_low, flat_high = flat_bounds(self.perception_config, discrete, *self._extras)
            where = flat_layout(self.perception_config, discrete, *self._extras)["payoffs"]
            spaces["payoffs"] = gymnasium.spaces.Box(
                flat_low[where].reshape(fa, 2), flat_high[where].reshape(fa, 2), dtype=np.float32
            )
        for name in ("intruder_mask", "target_mask", "defender_mask", "action_mask"):
            if name in shapes:
                spaces[name] = gymnasium.spaces.MultiBinary(shapes[name][0])
        return gymnasium.spaces.Dict({name: spaces[name] for name in shapes})

    @property
    def flat_layout(self) -> dict[str, slice]:
        """Slice of each entry in a defender's ``flat`` observation (:mod:`~.layout`)."""
        return flat_layout(self.perception_config, self.action_type == "discrete", *self._extras)

    @property
    def _extras(self) -> tuple[bool, bool]:
        """The optional defender entries: ``target_mask`` and ``payoffs``."""
        return self.options.observe_target, self.options.observe_payoff

    def action_space(self, agent: str) -> gymnasium.Space:
        """Defenders: ``Discrete(N_A^f + 1)``; intruders: ``Discrete(intruder_actions)``; or
        ``Box(-pi, pi, (1,))`` for both (the same object at every call)."""
        self._check_agent(agent)
        if agent not in self._action_spaces:
            group = self._member[agent][0]
            if self.action_type == "discrete":
                count = (
                    self.hold_action + 1 if group == "defender" else self.engine.intruder_n_actions
                )
                space: gymnasium.Space = gymnasium.spaces.Discrete(count)
            else:
                space = gymnasium.spaces.Box(-np.pi, np.pi, (1,), dtype=np.float32)
            self._action_spaces[agent] = space
        return self._action_spaces[agent]

    @property
    def hold_action(self) -> int:
        """The discrete action that holds position."""
        return self.perception_config.n_intruder_features

    @property
    def state_space(self) -> gymnasium.spaces.Box:
        """Global state: defenders ``[psi, phi, alive]`` then intruders ``[x, y, alive]``."""
        if self._state_space is None:
            size = 3 * (self.n_defenders + self.n_intruders)
            self._state_space = gymnasium.spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        return self._state_space

    # -- episode --------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        """Start a new game.

        Args:
            seed: the scenario seed (``sample_scenario(..., seed=seed)``, so the game equals
                game 0 of a batch drawn with that seed); it also seeds the draws of later
                unseeded resets. Without any seed, scenarios come from fresh OS entropy.
            options: optional ``{"scenario": Scenario}`` to start from a given single-game
                scenario instead of a sampled one; any other key is refused (the game's
                options are the constructor's, a reset cannot change them), but for the
                placeholder ``{"options": ...}`` that PettingZoo's API tests pass.
        """
        if options is not None and not isinstance(options, dict):
            raise PerimeterDefenseError(f"reset options must be a dict; got {options!r}")
        options = dict(options or {})
        given = options.pop("scenario", None)
        # the one exception: PettingZoo's own API tests pass {"options": 1} as a placeholder
        options.pop("options", None)
        if options:
            raise PerimeterDefenseError(
                f"reset takes only the option 'scenario'; got {', '.join(map(repr, options))}"
                " (game options are given to the constructor)"
            )
        if given is not None and not (isinstance(given, Scenario) and given.games == 1):
            raise PerimeterDefenseError("options['scenario'] must be a Scenario holding one game")
        self.engine.reset(seed=seed, scenario=given)
        self._started = True
        self.agents = self.possible_agents[:]
        observations = self._observations(self.agents)
        infos = {a: self._info(a) for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance the game by one decision step; ``actions`` maps live agents to actions.

        A live defender missing from ``actions`` holds (discrete) or heads down to the base
        point below it (continuous, ``theta = 0``); a live intruder missing from them runs
        straight at the dome. Actions for agents that already left are ignored.
        """
        self._require_game()
        self._check_actions(actions)
        acting = self.agents[:]
        engine = self.engine
        discrete = self.action_type == "discrete"
        batch: dict[str, np.ndarray] = {}
        if "defender" in self.groups:
            batch["defender"] = (
                np.full((1, self.n_defenders), self.hold_action, dtype=np.int64)
                if discrete
                else np.zeros((1, self.n_defenders))
            )
        if "intruder" in self.groups:
            batch["intruder"] = (
                np.full((1, self.n_intruders), (engine.intruder_n_actions - 1) // 2, np.int64)
                if discrete
                else np.zeros((1, self.n_intruders))
            )
        for agent in acting:
            if agent in actions:
                group, i = self._member[agent]
                batch[group][0, i] = self._action(group, actions[agent])
        _, reward, terminated, truncated = engine.step(
            batch if len(self.groups) > 1 else batch[self.groups[0]]
        )
        rewards_by_group = reward if isinstance(reward, dict) else {self.groups[0]: reward}
        game = engine.game
        over, cut = bool(terminated[0]), bool(truncated[0])
        observations = self._observations(acting)
        rewards, terminations, truncations = {}, {}, {}
        for agent in acting:
            group, i = self._member[agent]
            if group == "defender":  # the team's, or its own (reward_sharing)
                rewards[agent] = float(engine.defender_rewards[0, i])
            else:
                rewards[agent] = float(rewards_by_group[group][0])
            alive = game.defender_alive if group == "defender" else game.intruder_alive
            terminations[agent] = over or not bool(alive[0, i])
            truncations[agent] = not terminations[agent] and cut
        infos = {a: self._info(a) for a in acting}
        self.agents = [a for a in acting if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _action(self, group: str, action: Any) -> Any:
        if self.action_type == "discrete":
            top = self.hold_action if group == "defender" else self.engine.intruder_n_actions - 1
            value = np.asarray(action)
            if value.size != 1 or not np.issubdtype(value.dtype, np.integer):
                raise PerimeterDefenseError(
                    f"a discrete action must be one integer; got {action!r}"
                )
            k = int(value.reshape(()))
            if not 0 <= k <= top:
                raise PerimeterDefenseError(f"discrete action must lie in [0, {top}]; got {k}")
            return k
        raw = np.asarray(action)
        if raw.dtype.kind not in "iuf":
            raise PerimeterDefenseError(
                f"a continuous action must be one finite angle; got {shorten(repr(action))}"
            )
        value = raw.astype(float).reshape(-1)
        if value.size != 1 or not np.isfinite(value[0]):
            raise PerimeterDefenseError(
                f"a continuous action must be one finite angle; got {action!r}"
            )
        return float(value[0])

    # -- the expert oracle ----------------------------------------------------------------
    def expert_targets(self) -> dict[str, int]:
        """Intruder index the centralised expert assigns to each live defender (``-1``: none)."""
        self._require_game()
        targets = self.engine.expert_targets()[0]
        return {a: int(targets[self._index[a]]) for a in self._live_defenders()}

    def expert_actions(self) -> dict[str, Any]:
        """The expert's action for each live defender, for imitation learning.

        Discrete: the slot holding the agent's expert target, or hold when it has none or
        the target is not among its candidates. Continuous: the breaching angle of the pair
        (agent, expert target) relative to the agent's azimuth, ``0`` without a target.
        """
        self._require_game()
        actions = self.engine.expert_actions()[0]
        if self.action_type == "discrete":
            return {a: int(actions[self._index[a]]) for a in self._live_defenders()}
        return {a: actions[self._index[a]].copy() for a in self._live_defenders()}

    def _live_defenders(self) -> list[str]:
        return [a for a in self.agents if self._member[a][0] == "defender"]

    # -- views ----------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """Global state, see :attr:`state_space`."""
        self._require_game()
        return self.engine.state()[0]

    @property
    def game(self) -> Game:
        """The wrapped single-game :class:`Game` (read it, do not step it)."""
        return self._require_game()

    def result(self):
        """:meth:`Game.result` of the current game."""
        return self._require_game().result()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an ``(H, W, 3)`` uint8 top view; ``human``: show it in a window."""
        if self.render_mode is None:
            warnings.warn("render() called without a render_mode", stacklevel=2)
            return None
        self._require_game()
        engine = self.engine
        frame = top_view_frame(
            engine.snapshot(0),
            engine.game.radius,
            self.scenario_config.arena_half_width * engine.game.radius,
        )
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None

    # -- helpers --------------------------------------------------------------------------
    def _check_agent(self, agent: str) -> None:
        if agent not in self._member:
            raise PerimeterDefenseError(
                f"unknown agent {agent!r}; agents are {', '.join(self.possible_agents)}"
            )

    def _check_actions(self, actions: object) -> None:
        """Refuse actions that are not keyed by agent names (PettingZoo's API), whether or not
        the game is over: a name that is no agent's would otherwise be dropped in silence."""
        if not isinstance(actions, Mapping):
            raise PerimeterDefenseError(
                f"actions must be a dict keyed by agent names; got {shorten(repr(actions))}"
            )
        unknown = [a for a in actions if a not in self._member]
        if unknown:
            raise PerimeterDefenseError(
                f"unknown agent(s) {shorten(unknown)} in actions; the agents are "
                f"{shorten(', '.join(self.possible_agents), 200)}"
            )

    def _require_game(self) -> Game:
        if not self._started:
            raise PerimeterDefenseError("call reset() before using the environment")
        return self.engine.game

    def _observations(self, agents: list[str]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for group in self.groups:
            arrays = self.engine.group_observation(group)
            for agent in agents:
                g, i = self._member[agent]
                if g != group:
                    continue
                if self.observation_type == "flat":
                    out[agent] = arrays["observation"][0, i]
                else:
                    # masks as int8, the dtype gymnasium's MultiBinary samples with
                    out[agent] = {
                        name: arrays[name][0, i].astype(np.int8)
                        if name == "action_mask"
                        else arrays[name][0, i]
                        for name in self._dict_entries(group)
                    }
        return out

    def _dict_entries(self, group: str) -> tuple[str, ...]:
        discrete = self.action_type == "discrete"
        if group == "intruder":
            return tuple(self.engine.intruder_shapes())
        return tuple(entry_shapes(self.perception_config, discrete, *self._extras))

    def _info(self, agent: str) -> dict[str, Any]:
        """Numbers and fixed-shape arrays only, so wrappers can stack them into tensors."""
        engine = self.engine
        group, i = self._member[agent]
        info: dict[str, Any] = {"time": float(engine.game.time[0])}
        flat_discrete = self.observation_type == "flat" and self.action_type == "discrete"
        if group == "defender":
            info["neighbours"] = engine.perception().neighbours[0, i].copy()
            info["target"] = int(engine.targets[0, i])
            if flat_discrete:
                info["action_mask"] = np.append(
                    engine.perception().candidate_mask[0, i], True
                ).astype(np.int8)
        elif flat_discrete:
            info["action_mask"] = np.ones(engine.intruder_n_actions, dtype=np.int8)
        return info

    def _show(self, frame: np.ndarray) -> None:
        import matplotlib

        if matplotlib.get_backend().lower() in ("agg", "pdf", "svg", "ps", "cairo", "template"):
            if not self._warned_display:
                warnings.warn(
                    "render_mode='human' needs an interactive matplotlib backend and a "
                    "display; no window is shown",
                    stacklevel=3,
                )
                self._warned_display = True
            return
        import matplotlib.pyplot as plt

        try:
            if self._window is None:
                fig, ax = plt.subplots()
                ax.set_axis_off()
                self._window = (fig, ax.imshow(frame))
            else:
                self._window[1].set_data(frame)
            plt.pause(1.0 / self.metadata["render_fps"])
        except Exception as exc:  # a display that goes away must not kill a training run
            if not self._warned_display:
                warnings.warn(f"cannot show the environment: {exc}", stacklevel=3)
                self._warned_display = True


def parallel_env(**kwargs: Any) -> PerimeterDefenseEnv:
    """The parallel environment; keyword arguments as :class:`PerimeterDefenseEnv`."""
    return PerimeterDefenseEnv(**kwargs)


def env(**kwargs: Any):
    """The same game as a PettingZoo AEC environment (agents act one after another)."""
    return parallel_to_aec(parallel_env(**kwargs))


#: PettingZoo's name for the unwrapped environment class.
raw_env = PerimeterDefenseEnv
