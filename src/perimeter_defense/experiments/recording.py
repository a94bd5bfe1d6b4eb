"""Play games and keep their trajectories (every step, game 0 or every game of the batch)."""

from __future__ import annotations

from typing import Any

import numpy as np

from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.outcome import GameResult
from perimeter_defense.sim.perception import PerceptionConfig
from perimeter_defense.sim.scenarios import Scenario
from perimeter_defense.sim.trajectory import Recorder, Trajectory


class _Recording(Policy):
    """The policy unchanged; its ``reset`` attaches a recorder to the game it is given."""

    def __init__(self, policy: Policy, recorder: Recorder) -> None:
        self.policy = policy
        self.recorder = recorder
        self.name = policy.name

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        self.recorder.attach(game)
        self.policy.reset(game, rng)

    def act(self, game: Game) -> np.ndarray:
        return self.policy.act(game)


def play_recorded(
    scenario: Scenario,
    policy: Policy,
    config: GameConfig = GameConfig(),
    perception: PerceptionConfig = PerceptionConfig(),
    seed: int = 0,
    games: str = "first",
    progress: bool = False,
    meta: dict[str, Any] | None = None,
) -> tuple[GameResult, Trajectory]:
    """:func:`~perimeter_defense.policies.rollout.play` that also records every step of
    game 0 (``games="first"``) or of every game (``"all"``); the games are the same."""
    recorder = Recorder(games)
    result = play(
        scenario, _Recording(policy, recorder), config, perception, seed=seed, progress=progress
    )
    return result, recorder.finish(result, meta)
