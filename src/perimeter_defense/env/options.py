"""The options every environment of the package accepts, checked once."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from perimeter_defense.env.layout import OBSERVATION_TYPES
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.sim.game import GameConfig
from perimeter_defense.sim.perception import MAX_FEATURES, PerceptionConfig
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import MAX_RADIUS, SCENARIOS, ScenarioConfig

#: Most discrete headings of an intruder (one every 0.1 degree): each step lays them all out.
MAX_INTRUDER_ACTIONS = 3600
#: Most observed slots of a whole batch: every defender's candidates and neighbours and every
#: intruder's nearest defenders, in every game. A slot takes about 120 bytes of perception and
#: observation arrays (measured), so the bound is about 2.4 GB; the default perception at
#: ``MAX_BATCH_AGENTS`` agents holds 18 million.
MAX_BATCH_SLOTS = 20_000_000

ACTION_TYPES = ("discrete", "continuous")
RENDER_MODES = ("rgb_array", "human")
#: Who learns: the defenders (the intruders play their strategy, the paper's equilibrium
#: one by default), the intruders (the defenders hold unless driven from outside), or both.
AGENT_MODES = ("defenders", "intruders", "both")
#: Each defender's reward: the team's (every capture and intrusion), or its own captures and
#: the team's intrusions (nobody owns an intrusion).
REWARD_SHARING = ("team", "own")

_GAME_FIELDS = tuple(f.name for f in fields(GameConfig))
_PERCEPTION_FIELDS = tuple(f.name for f in fields(PerceptionConfig))
_SCENARIO_FIELDS = tuple(f.name for f in fields(ScenarioConfig) if f.name != "name")
OPTIONS = sorted(
    (
        "n_defenders",
        "n_intruders",
        "scenario",
        "radius",
        "action_type",
        "observation_type",
        "capture_reward",
        "intrusion_penalty",
        "render_mode",
        "max_cycles",
        "game_config",
        "perception_config",
        "preset",
        "agents",
        "intruder_actions",
        "intruder_observed_defenders",
        "render_game",
        "observe_target",
        "observe_payoff",
        "reward_sharing",
    )
    + _GAME_FIELDS
    + _PERCEPTION_FIELDS
    + _SCENARIO_FIELDS
)


@dataclass(frozen=True)
class EnvOptions:
    """Checked options of an environment (see ``perimeter_defense.env.PerimeterDefenseEnv``)."""

    n_defenders: int
    n_intruders: int
    scenario_config: ScenarioConfig
    game_config: GameConfig
    perception_config: PerceptionConfig
    radius: float | None
    action_type: str
    observation_type: str
    capture_reward: float
    intrusion_penalty: float
    render_mode: str | None
    max_cycles: int | None
    agents: str = "defenders"
    """Who the agents are: ``defenders``, ``intruders`` or ``both`` (``AGENT_MODES``)."""
    intruder_actions: int = 9
    """Discrete intruder actions: breaching points evenly spread over the reachable arc."""
    intruder_observed_defenders: int = 5
    """Nearest alive defenders in an intruder's observation."""
    render_game: int = 0
    """The game of a batch that ``render`` draws."""
    observe_target: bool = False
    """Add ``target_mask`` to defender observations: which slot holds the current target."""
    observe_payoff: bool = False
    """Add ``payoffs`` to defender observations: each candidate pair's payoff and aim."""
    reward_sharing: str = "team"
    """Each defender's reward: ``team`` or ``own`` (its captures, the team's intrusions)."""

    @property
    def discrete(self) -> bool:
        return self.action_type == "discrete"

    @property
    def groups(self) -> tuple[str, ...]:
        """The agent groups, ``defender`` and/or ``intruder``, in that order."""
        return {
            "defenders": ("defender",),
            "intruders": ("intruder",),
            "both": ("defender", "intruder"),
        }[self.agents]


def parse_options(
    name: str,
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
    preset: str | None = None,
    agents: str = "defenders",
    intruder_actions: int = 9,
    intruder_observed_defenders: int = 5,
    render_game: int = 0,
    observe_target: bool = False,
    observe_payoff: bool = False,
    reward_sharing: str = "team",
    **kwargs: Any,
) -> EnvOptions:
    """Check the options of environment ``name``; anything unknown raises.

    ``preset`` (``perimeter_defense.sim.presets``) gives the scenario, game and perception
    settings that the other options then override.
    """
    base = Rules.from_options(preset=preset)
    game_fields = {k: kwargs.pop(k) for k in _GAME_FIELDS if k in kwargs}
    perception_fields = {k: kwargs.pop(k) for k in _PERCEPTION_FIELDS if k in kwargs}
    scenario_fields = {k: kwargs.pop(k) for k in _SCENARIO_FIELDS if k in kwargs}
    if kwargs:  # VMAS-style check that every keyword was consumed
        raise PerimeterDefenseError(
            f"unknown option(s) {sorted(kwargs)} for {name}; allowed: {', '.join(OPTIONS)}"
        )
    n_defenders = count("n_defenders", n_defenders)
    if n_defenders < 1:  # as --defenders: a game without defenders has nobody to act
        raise PerimeterDefenseError(f"n_defenders must be at least 1; got {n_defenders!r}")
    n_intruders = n_defenders if n_intruders is None else count("n_intruders", n_intruders)
    if scenario is None:
        scenario = base.scenario
    elif isinstance(scenario, str):
        scenario = replace(base.scenario, name=scenario)
    if not isinstance(scenario, ScenarioConfig):
        raise PerimeterDefenseError(
            f"scenario must be a family name or a ScenarioConfig; got {scenario!r}"
        )
    scenario_config = _replace("scenario", scenario, scenario_fields)
    if scenario_config.name not in SCENARIOS:
        raise PerimeterDefenseError(
            f"unknown scenario {scenario_config.name!r}; choose one of {', '.join(SCENARIOS)}"
        )
    for name, given, kind in (
        ("game_config", game_config, GameConfig),
        ("perception_config", perception_config, PerceptionConfig),
    ):
        if given is not None and not isinstance(given, kind):
            raise PerimeterDefenseError(f"{name} must be a {kind.__name__}; got {given!r}")
    game = _replace("game", game_config or base.game, game_fields)
    perception = _replace("perception", perception_config or base.perception, perception_fields)
    if radius is not None and not (is_number(radius) and 0 < radius <= MAX_RADIUS):
        raise PerimeterDefenseError(
            f"radius must be a positive number of at most {MAX_RADIUS:g} m; got {radius!r}"
        )
    if action_type not in ACTION_TYPES:
        raise PerimeterDefenseError(
            f"unknown action_type {action_type!r}; choose one of {', '.join(ACTION_TYPES)}"
        )
    if observation_type not in OBSERVATION_TYPES:
        raise PerimeterDefenseError(
            f"unknown observation_type {observation_type!r}; choose one of "
            f"{', '.join(OBSERVATION_TYPES)}"
        )
    for label, value in (
        ("capture_reward", capture_reward),
        ("intrusion_penalty", intrusion_penalty),
    ):
        if not (is_number(value) and math.isfinite(value)):
            raise PerimeterDefenseError(f"{label} must be a finite number; got {value!r}")
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise PerimeterDefenseError(
            f"unknown render_mode {render_mode!r}; choose one of {', '.join(RENDER_MODES)}"
        )
    if max_cycles is not None and count("max_cycles", max_cycles) < 1:
        raise PerimeterDefenseError(
            f"max_cycles must be at least 1 (None: only t_max ends a game); got {max_cycles!r}"
        )
    if agents not in AGENT_MODES:
        raise PerimeterDefenseError(
            f"unknown agents {agents!r}; choose one of {', '.join(AGENT_MODES)}"
        )
    if not 1 <= count("intruder_actions", intruder_actions) <= MAX_INTRUDER_ACTIONS:
        raise PerimeterDefenseError(
            f"intruder_actions must lie in [1, {MAX_INTRUDER_ACTIONS}]; got {intruder_actions!r}"
        )
    if count("intruder_observed_defenders", intruder_observed_defenders) > MAX_FEATURES:
        raise PerimeterDefenseError(
            f"intruder_observed_defenders must be at most {MAX_FEATURES:,}; got"
            f" {intruder_observed_defenders:,}"
        )
    count("render_game", render_game)
    if reward_sharing not in REWARD_SHARING:
        raise PerimeterDefenseError(
            f"reward_sharing must be one of {', '.join(REWARD_SHARING)}; got {reward_sharing!r}"
        )
    for flag, value in (("observe_target", observe_target), ("observe_payoff", observe_payoff)):
        if not isinstance(value, (bool, np.bool_)):
            raise PerimeterDefenseError(f"{flag} must be a bool; got {value!r}")
    return EnvOptions(
        n_defenders=n_defenders,
        n_intruders=n_intruders,
        scenario_config=scenario_config,
        game_config=game,
        perception_config=perception,
        radius=None if radius is None else float(radius),
        action_type=action_type,
        observation_type=observation_type,
        capture_reward=float(capture_reward),
        intrusion_penalty=float(intrusion_penalty),
        render_mode=render_mode,
        max_cycles=None if max_cycles is None else int(max_cycles),
        agents=agents,
        intruder_actions=int(intruder_actions),
        intruder_observed_defenders=int(intruder_observed_defenders),
        render_game=int(render_game),
        observe_target=bool(observe_target),
        observe_payoff=bool(observe_payoff),
        reward_sharing=reward_sharing,
    )


def check_batch_slots(games: int, options: EnvOptions) -> None:
    """Raise if ``games`` games of these options observe more than :data:`MAX_BATCH_SLOTS`
    slots at once (checked at construction: every reset allocates them all)."""
    perception = options.perception_config
    per_game = (
        options.n_defenders * (perception.n_intruder_features + perception.n_defender_features)
        + options.n_intruders * options.intruder_observed_defenders
    )
    if games * per_game > MAX_BATCH_SLOTS:
        raise PerimeterDefenseError(
            f"{games:,} games of {options.n_defenders:,} vs {options.n_intruders:,} observe"
            f" {games * per_game:,} slots at once (N_A^f {perception.n_intruder_features},"
            f" N_D^f {perception.n_defender_features}, intruder_observed_defenders"
            f" {options.intruder_observed_defenders}), over the limit of {MAX_BATCH_SLOTS:,};"
            " lower num_envs, the team size or the counts"
        )


def count(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise PerimeterDefenseError(f"{name} must be a non-negative integer; got {value!r}")
    return int(value)


def is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _replace(stage: str, config: Any, changes: dict[str, Any]) -> Any:
    try:
        return replace(config, **changes) if changes else config
    except TypeError as exc:
        raise PerimeterDefenseError(f"bad {stage} option: {exc}") from None
