"""``B`` games stepped together as one environment, on NumPy arrays (no PyTorch).

:class:`BatchedEnv` is the one engine of every environment of the package: the PettingZoo
:class:`~perimeter_defense.env.parallel.PerimeterDefenseEnv` is a view of a batch of one,
and :func:`perimeter_defense.env.torchrl_env` wraps a batch of ``B``. After ``reset(seed=s)``
game ``b`` is the game ``parallel_env().reset(seed=s + b)`` starts. The agent count is fixed:
a captured defender stays in the arrays with ``alive`` false, an empty candidate view and
only ``hold`` legal.

Agents (option ``agents``): ``defenders`` (default; the intruders play their strategy from
:class:`~perimeter_defense.sim.game.GameConfig`, the paper's equilibrium ``matched`` one by
default), ``intruders`` (the defenders play ``defender_policy``, the expert by default) or
``both``. With one group, observations, actions and rewards are that group's arrays; with
both they are ``{"defender": ..., "intruder": ...}`` mappings.

A decision step is ``replan_every`` game steps, cut short by any capture or intrusion. Each
game ends on its own: ``terminated`` when no intruder or no defender is left, else
``truncated`` at ``t_max`` (or ``max_cycles`` decision steps). A finished game stands still,
with zero reward, until :meth:`BatchedEnv.reset_games` draws it anew (partial reset); the
others go on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from perimeter_defense.env.kernels import opponents, perceive
from perimeter_defense.env.layout import (
    action_mask,
    candidate_payoffs,
    flat_size,
    flatten,
    intruder_arrays,
    intruder_entry_shapes,
    intruder_headings,
    observation_arrays,
)
from perimeter_defense.env.options import check_batch_slots, parse_options
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.expert import ExpertPolicy
from perimeter_defense.sim.bounds import check_batch_size, check_game_size
from perimeter_defense.sim.game import (
    Game,
    GameConfig,
    apply_overrides,
    row_mask,
)
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED, Snapshot
from perimeter_defense.sim.perception import Observation
from perimeter_defense.sim.scenarios import Scenario, radius_for, sample_scenario
from perimeter_defense.sim.solver import solve_pairs

_SEED_SPAN = 2**31 - 1


def real_angles(actions: np.ndarray, what: str) -> np.ndarray:
    """``actions`` as float angles; a complex, boolean or non-numeric array is refused (a cast
    would drop an imaginary part with only a warning)."""
    if actions.dtype.kind not in "iuf":
        raise PerimeterDefenseError(f"{what} must be real numbers; got dtype {actions.dtype}")
    return actions.astype(float)


def check_seed(seed: object) -> None:
    """Raise unless ``seed`` is None or a non-negative integer (the environments' seeds)."""
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PerimeterDefenseError(f"seed must be a non-negative integer; got {seed!r}")


class BatchedEnv:
    """``num_envs`` games of the N-vs-M game; options as :func:`perimeter_defense.env.parallel_env`.

    Attributes:
        num_envs: ``B``; n_defenders: ``N``; n_intruders: ``M``.
        groups: the agent groups, ``("defender",)``, ``("intruder",)`` or both.
        n_actions: ``N_A^f + 1`` (defenders, discrete); obs_size: length of a defender's flat
            observation; intruder_n_actions and intruder_obs_size: the same for intruders.
        game: the batched :class:`Game` (read it, do not step it).
    """

    name = "perimeter_defense_batched_v0"

    def __init__(
        self,
        num_envs: int = 64,
        seed: int | None = None,
        defender_policy: str | Policy = "expert",
        **options: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise PerimeterDefenseError(f"num_envs must be a positive integer; got {num_envs!r}")
        if num_envs < 1:
            raise PerimeterDefenseError(f"num_envs must be a positive integer; got {num_envs!r}")
        check_seed(seed)
        self.options = parse_options(self.name, **options)
        # every game's state is allocated at reset: refuse an impossible batch at once
        check_batch_size(int(num_envs), self.options.n_defenders, self.options.n_intruders)
        check_batch_slots(int(num_envs), self.options)
        # and a game too long to play, before reset finds it
        game = self.options.game_config
        r = self.options.radius
        if r is None:
            r = radius_for(self.options.n_defenders, self.options.scenario_config)
        check_game_size(self.options.n_defenders, self.options.n_intruders, game.horizon(r), game)
        if self.options.render_mode == "human":
            raise PerimeterDefenseError("the batched environment renders rgb_array only")
        self.num_envs = int(num_envs)
        if self.options.render_game >= self.num_envs:
            raise PerimeterDefenseError(
                f"render_game must lie in [0, {self.num_envs - 1}]; got {self.options.render_game}"
            )
        self.render_mode = self.options.render_mode
        self.render_game = self.options.render_game
        self.n_defenders = self.options.n_defenders
        self.n_intruders = self.options.n_intruders
        self.groups = self.options.groups
        self.discrete = self.options.discrete
        self.flat = self.options.observation_type == "flat"
        perception = self.options.perception_config
        self.n_actions = perception.n_intruder_features + 1
        self.observe_target = self.options.observe_target
        self.observe_payoff = self.options.observe_payoff
        self.obs_size = flat_size(
            perception, self.discrete, self.observe_target, self.observe_payoff
        )
        self.intruder_n_actions = self.options.intruder_actions
        self.intruder_obs_size = sum(int(np.prod(s)) for s in self.intruder_shapes().values())
        self.defender_policy: Policy | None = None
        if "defender" not in self.groups:
            if isinstance(defender_policy, str):
                from perimeter_defense.policies.registry import make_policy

                defender_policy = make_policy(defender_policy)
            self.defender_policy = defender_policy
        b, n = self.num_envs, self.n_defenders
        self.cycles = np.zeros(b, dtype=np.int64)
        self.terminated = np.zeros(b, dtype=bool)
        self.truncated = np.zeros(b, dtype=bool)
        self.targets = np.full((b, n), -1, dtype=np.int64)
        #: each defender's reward of the last step (``reward_sharing``), ``(B, N)``
        self.defender_rewards = np.zeros((b, n))
        self.config: GameConfig = self.options.game_config
        self._rng = np.random.default_rng(seed)
        self._game: Game | None = None
        self._perception: Observation | None = None

    def intruder_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape of each entry of an intruder's observation (``layout``)."""
        return intruder_entry_shapes(
            self.options.intruder_observed_defenders, self.intruder_n_actions, self.discrete
        )

    # -- episodes -------------------------------------------------------------------------
    @property
    def game(self) -> Game:
        if self._game is None:
            raise PerimeterDefenseError("call reset() before using the environment")
        return self._game

    def seed(self, seed: int | None) -> None:
        """Reseed the draws of later resets."""
        check_seed(seed)
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, scenario: Scenario | None = None) -> Any:
        """Draw all ``B`` games anew (games ``seed ... seed + B - 1`` when ``seed`` is given).

        ``scenario``: start from these ``B`` games instead (its rule overrides apply).
        """
        if seed is not None:
            check_seed(seed)
            self._rng = np.random.default_rng(int(seed))
        self.config = self.options.game_config
        if scenario is not None:
            scenario = self._check_scenario(scenario)
            if scenario.overrides:
                self.config = apply_overrides(self.config, scenario.overrides)
        else:
            first = int(seed) if seed is not None else self._draw_seed(self.num_envs)
            scenario = self._scenario(first, self.num_envs)
        self._game = Game(scenario, self.config, self.options.perception_config)
        self._perception = None
        self.cycles[:] = 0
        self.terminated[:] = False
        self.truncated[:] = False
        self.targets[:] = -1
        self.defender_rewards[:] = 0.0
        return self.observation()

    def reset_games(self, which: np.ndarray) -> Any:
        """Draw the games where ``which`` is true anew; the others go on.

        ``which``: a ``(B,)`` boolean array, or a list of ``B`` bools (``Game.reset_rows``).
        """
        which = row_mask(which, self.num_envs)
        if self._game is None or which.all():
            return self.reset()
        k = int(which.sum())
        if k:
            self._game.reset_rows(which, self._scenario(self._draw_seed(k), k))
            self._perception = None
            self.cycles[which] = 0
            self.terminated[which] = False
            self.truncated[which] = False
            self.targets[which] = -1
            self.defender_rewards[which] = 0.0
        return self.observation()

    def _draw_seed(self, k: int) -> int:
        return int(self._rng.integers(_SEED_SPAN - k))

    def _scenario(self, first: int, k: int) -> Scenario:
        return sample_scenario(
            self.n_defenders,
            self.n_intruders,
            seed=first,
            games=k,
            config=self.options.scenario_config,
            radius=self.options.radius,
        )

    def _check_scenario(self, scenario: object) -> Scenario:
        if not isinstance(scenario, Scenario) or scenario.games != self.num_envs:
            raise PerimeterDefenseError(
                f"the scenario must be a Scenario holding {self.num_envs} game(s)"
            )
        if (scenario.n_defenders, scenario.n_intruders) != (self.n_defenders, self.n_intruders):
            raise PerimeterDefenseError(
                f"scenario has {scenario.n_defenders} vs {scenario.n_intruders} agents; the "
                f"environment was built for {self.n_defenders} vs {self.n_intruders}"
            )
        return scenario

    # -- stepping -------------------------------------------------------------------------
    @property
    def done(self) -> np.ndarray:
        """``(B,)`` bool, finished games (terminated or truncated)."""
        return self.terminated | self.truncated

    def step(self, actions: Any) -> tuple[Any, Any, np.ndarray, np.ndarray]:
        """One decision step of every unfinished game.

        Args:
            actions: the learning group's actions, or ``{group: actions}`` with both groups.
                Defenders: ``(B, N)`` integer slots (discrete; ``N_A^f`` holds) or ``(B, N)``
                / ``(B, N, 1)`` breaching angles relative to each defender's azimuth.
                Intruders: ``(B, M)`` breaching-point indices (discrete,
                ``layout.intruder_headings``) or ``(B, M)`` / ``(B, M, 1)`` breaching angles
                relative to each intruder's azimuth.

        Returns:
            ``observation``, ``reward`` (``(B,)``, the group's team reward; a mapping with both
            groups: the intruders' reward is minus the defenders'), ``terminated (B,)``,
            ``truncated (B,)``.
        """
        game = self.game
        if not isinstance(actions, Mapping):
            if len(self.groups) != 1:
                raise PerimeterDefenseError(
                    "with agents='both' actions must be {'defender': ..., 'intruder': ...}"
                )
            actions = {self.groups[0]: actions}
        unknown = set(actions) - set(self.groups)
        if unknown or len(actions) != len(self.groups):
            raise PerimeterDefenseError(
                f"actions must name the groups {list(self.groups)}; got {sorted(actions)}"
            )
        frozen = self.done.copy()
        before = _tally(game)
        captured_before = game.captured_by.copy() if self.options.reward_sharing == "own" else None
        if "defender" in self.groups:
            targets, headings = self._defender_orders(actions["defender"])
        else:
            assert self.defender_policy is not None
            targets, headings = np.asarray(self.defender_policy.act(game), np.int64), None
        steer = None
        if "intruder" in self.groups:
            steer = self._intruder_orders(actions["intruder"])
        targets = np.where(frozen[:, None], -1, targets)
        self.targets = targets
        event = np.zeros(self.num_envs, dtype=bool)
        for _ in range(self.config.replan_every):
            stepping = ~frozen & ~event & ~game.done
            if not stepping.any():
                break
            event |= _step_some(game, targets, headings, steer, ~stepping) & stepping
        self._perception = None
        self.cycles += ~frozen
        captures, intrusions = _tally(game)
        reward = self.options.capture_reward * (captures - before[0])
        reward = reward - self.options.intrusion_penalty * (intrusions - before[1])
        reward = np.where(frozen, 0.0, reward)
        self.defender_rewards = self._defender_rewards(
            reward, captured_before, intrusions - before[1]
        )
        terminated = ~game.intruder_alive.any(axis=1) | ~game.defender_alive.any(axis=1)
        out_of_time = game.time >= game.t_max - 1e-9
        if self.options.max_cycles is not None:
            out_of_time |= self.cycles >= self.options.max_cycles
        self.terminated = self.terminated | (~frozen & terminated)
        self.truncated = self.truncated | (~frozen & ~terminated & out_of_time)
        rewards = {"defender": reward, "intruder": -reward}
        out_reward: Any = rewards[self.groups[0]] if len(self.groups) == 1 else rewards
        return self.observation(), out_reward, self.terminated.copy(), self.truncated.copy()

    def _defender_rewards(
        self, team: np.ndarray, captured_before: np.ndarray | None, intrusions: np.ndarray
    ) -> np.ndarray:
        """``(B, N)``: the team reward for everyone, or (``own``) each defender's captures of
        this step and the team's intrusions."""
        b, n = self.num_envs, self.n_defenders
        if captured_before is None:
            return np.broadcast_to(team[:, None], (b, n)).copy()
        game = self.game
        fresh = (game.captured_by >= 0) & (captured_before < 0)
        own = np.zeros((b, n))
        rows, cols = np.nonzero(fresh)
        np.add.at(own, (rows, game.captured_by[rows, cols]), 1.0)
        # a game frozen before this step moved nothing: no capture, no intrusion, zero
        return (
            self.options.capture_reward * own - self.options.intrusion_penalty * intrusions[:, None]
        )

    def _defender_orders(self, actions: Any) -> tuple[np.ndarray, np.ndarray | None]:
        game = self.game
        b, n = self.num_envs, self.n_defenders
        actions = np.asarray(actions)
        if actions.shape == (b, n, 1):
            actions = actions[..., 0]
        if actions.shape != (b, n):
            raise PerimeterDefenseError(f"actions must have shape {(b, n)}; got {actions.shape}")
        if not self.discrete:
            theta = real_angles(actions, "continuous actions")
            if not np.isfinite(theta).all():
                raise PerimeterDefenseError("continuous actions must be finite angles")
            headings = wrap_angle(game.defenders[..., 0] + theta)
            return np.full((b, n), -1, dtype=np.int64), headings
        if not np.issubdtype(actions.dtype, np.integer):
            raise PerimeterDefenseError(f"discrete actions must be integers; got {actions.dtype}")
        fa = self.n_actions - 1
        if (actions < 0).any() or (actions > fa).any():
            raise PerimeterDefenseError(f"discrete actions must lie in [0, {fa}]")
        candidates = self.perception().candidates
        slot = np.minimum(actions, max(fa - 1, 0))[..., None]
        chosen = np.take_along_axis(candidates, slot, -1)[..., 0] if fa else -1
        return np.where(actions < fa, chosen, -1), None

    def _intruder_orders(self, actions: Any) -> np.ndarray:
        game = self.game
        b, m = self.num_envs, self.n_intruders
        actions = np.asarray(actions)
        if actions.shape == (b, m, 1):
            actions = actions[..., 0]
        if actions.shape != (b, m):
            raise PerimeterDefenseError(
                f"intruder actions must have shape {(b, m)}; got {actions.shape}"
            )
        if self.discrete:
            if not np.issubdtype(actions.dtype, np.integer):
                raise PerimeterDefenseError(
                    f"discrete intruder actions must be integers; got {actions.dtype}"
                )
            top = self.intruder_n_actions - 1
            if (actions < 0).any() or (actions > top).any():
                raise PerimeterDefenseError(f"discrete intruder actions must lie in [0, {top}]")
        elif not np.isfinite(real_angles(actions, "continuous intruder actions")).all():
            raise PerimeterDefenseError("continuous intruder actions must be finite angles")
        azimuth = intruder_headings(
            game.intruders,
            game.radius,
            actions.astype(float),
            self.intruder_n_actions,
            self.discrete,
        )
        return np.where(game.intruder_alive, azimuth, np.nan)

    # -- views ----------------------------------------------------------------------------
    def perception(self) -> Observation:
        """Every defender's perception at the current state (``kernels.perceive``), cached."""
        if self._perception is None:
            g = self.game
            self._perception = perceive(
                g.defenders,
                g.intruders,
                g.radius,
                g.defender_alive,
                g.intruder_alive,
                g.perception_config,
                game=g,
            )
        return self._perception

    def observation(self) -> Any:
        """The learning group's observation; ``{group: observation}`` with both groups."""
        out = {group: self.group_observation(group) for group in self.groups}
        return out[self.groups[0]] if len(self.groups) == 1 else out

    def group_observation(self, group: str) -> dict[str, np.ndarray]:
        """One group's observation, arrays ``(B, N or M, ...)``.

        Defenders: ``{"observation": (B, N, D)}`` (flat) or the ``Dict`` entries; then
        ``action_mask`` (discrete, bool), ``alive``, and the communication graph:
        ``neighbours`` ``(B, N, N_D^f)`` int64 defender indices (``-1`` padded) and
        ``neighbour_mask`` bool. Intruders: ``observation`` ``(B, M, D_I)`` or the entries
        of ``layout.intruder_arrays``, ``action_mask`` (discrete), ``alive``.
        """
        game = self.game
        if group == "intruder":
            arrays = intruder_arrays(
                game.defenders,
                game.intruders,
                game.radius,
                game.defender_alive,
                game.intruder_alive,
                self.options.intruder_observed_defenders,
                self.intruder_n_actions,
                self.discrete,
            )
            out = {"observation": flatten(arrays)} if self.flat else arrays
            if self.discrete:
                out["action_mask"] = arrays["action_mask"].astype(bool)
            out["alive"] = game.intruder_alive.copy()
            return out
        obs = self.perception()
        payoffs = None
        if self.observe_payoff:
            payoffs = candidate_payoffs(
                obs, game.defenders, game.intruders, game.radius, game.config.speed_ratio
            )
        arrays = observation_arrays(
            obs, self.discrete, self.targets if self.observe_target else None, payoffs
        )
        out = {"observation": flatten(arrays)} if self.flat else arrays
        if self.discrete:
            out["action_mask"] = action_mask(obs)
        out["alive"] = game.defender_alive.copy()
        out["neighbours"] = obs.neighbours
        out["neighbour_mask"] = obs.neighbour_mask
        return out

    def random_actions(self, rng: np.random.Generator) -> Any:
        """A uniformly drawn legal action for every agent (discrete) or a random heading;
        ``{group: actions}`` with both groups."""
        out = {group: self._random(group, rng) for group in self.groups}
        return out[self.groups[0]] if len(self.groups) == 1 else out

    def _random(self, group: str, rng: np.random.Generator) -> np.ndarray:
        b = self.num_envs
        if group == "intruder":
            m = self.n_intruders
            if not self.discrete:
                return rng.uniform(-np.pi / 2, np.pi / 2, (b, m, 1)).astype(np.float32)
            return rng.integers(self.intruder_n_actions, size=(b, m))
        if not self.discrete:
            return rng.uniform(-np.pi, np.pi, (b, self.n_defenders, 1)).astype(np.float32)
        mask = action_mask(self.perception())
        keys = np.where(mask, rng.random(mask.shape), -1.0)
        return np.argmax(keys, axis=-1)

    def expert_targets(self) -> np.ndarray:
        """``(B, N)`` the intruder the centralised expert assigns to each defender, ``-1``."""
        return ExpertPolicy().act(self.game)

    def expert_actions(self) -> np.ndarray:
        """The expert's defender actions, for imitation learning.

        Discrete: ``(B, N)`` the slot holding each defender's expert target, ``hold`` when it
        has none or the target is not among its candidates. Continuous: ``(B, N, 1)`` the
        breaching angle of the pair (defender, expert target) relative to the defender's
        azimuth, ``0`` without a target.
        """
        game = self.game
        targets = self.expert_targets()
        if self.discrete:
            candidates = self.perception().candidates
            hit = (candidates == targets[..., None]) & (targets[..., None] >= 0)
            return np.where(hit.any(-1), np.argmax(hit, axis=-1), self.n_actions - 1)
        theta = np.zeros(targets.shape)
        gi, di = np.nonzero(targets >= 0)
        if gi.size:
            azimuth, _ = solve_pairs(
                game.defenders[gi, di],
                game.intruders[gi, targets[gi, di]],
                game.radius,
                game.config.speed_ratio,
                validate=False,
            )
            theta[gi, di] = wrap_angle(azimuth - game.defenders[gi, di, 0])
        return theta[..., None].astype(np.float32)

    def state(self) -> np.ndarray:
        """``(B, 3 (N + M))`` global state: defenders ``[psi, phi, alive]``, then intruders
        ``[x, y, alive]``."""
        game = self.game
        d = np.concatenate([game.defenders, game.defender_alive[..., None]], axis=-1)
        a = np.concatenate([game.intruders, game.intruder_alive[..., None]], axis=-1)
        b = self.num_envs
        return np.concatenate([d.reshape(b, -1), a.reshape(b, -1)], axis=1).astype(np.float32)

    def neighbours(self) -> np.ndarray:
        """``(B, N, N_D^f)`` communication neighbours of each defender, ``-1`` padded."""
        return self.perception().neighbours

    def captures(self) -> np.ndarray:
        """``(B,)`` captures so far in each game."""
        return _tally(self.game)[0]

    def intrusions(self) -> np.ndarray:
        """``(B,)`` intrusions so far in each game."""
        return _tally(self.game)[1]

    def snapshot(self, game: int | None = None) -> Snapshot:
        """The current instant of game ``game`` (default ``render_game``), for pictures."""
        g = self.render_game if game is None else int(game)
        s = self.game
        return Snapshot(
            float(s.time[g]),
            s.defenders[g].copy(),
            s.intruders[g].copy(),
            s.defender_alive[g].copy(),
            s.intruder_alive[g].copy(),
            s.breaching[g].copy(),
            self.targets[g].copy(),
            None if s.vehicles is None else s.vehicles.positions[g].copy(),
        )

    def render(self, game: int | None = None) -> np.ndarray | None:
        """``(H, W, 3)`` uint8 top view of game ``game`` (default ``render_game``);
        ``None`` (with a warning) without ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            import warnings

            warnings.warn("render() called without a render_mode", stacklevel=2)
            return None
        return top_view_frame(
            self.snapshot(game),
            self.game.radius,
            self.options.scenario_config.arena_half_width * self.game.radius,
        )


def batched_env(num_envs: int = 64, seed: int | None = None, **options: Any) -> BatchedEnv:
    """:class:`BatchedEnv` of ``num_envs`` games."""
    return BatchedEnv(num_envs=num_envs, seed=seed, **options)


def top_view_frame(snapshot: Snapshot, radius: float, extent: float) -> np.ndarray:
    """The top view of ``snapshot`` as an ``(H, W, 3)`` uint8 array (the same size always)."""
    import matplotlib.pyplot as plt

    from perimeter_defense.plotting import plot_top_view

    fig = plot_top_view(snapshot, radius, extent=extent)
    fig.set_dpi(80)
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]
    plt.close(fig)
    return frame


def _tally(game: Game) -> tuple[np.ndarray, np.ndarray]:
    return (game.outcome == CAPTURED).sum(1), (game.outcome == INTRUDED).sum(1)


def _step_some(
    game: Game,
    targets: np.ndarray,
    headings: np.ndarray | None,
    intruder_headings: np.ndarray | None,
    frozen: np.ndarray,
) -> np.ndarray:
    """``game.step`` that leaves the ``frozen`` games as they are.

    The intruders' opponents come from the compiled kernel (the same as the game's own search);
    steered intruders need none.
    """
    if intruder_headings is not None:
        opp: np.ndarray | None = np.full(game.intruder_alive.shape, -1, dtype=np.int64)
    else:
        opp = opponents(game, targets)
    return game.step(
        targets,
        opponents=opp,
        headings=headings,
        intruder_headings=intruder_headings,
        frozen=frozen,
    )
