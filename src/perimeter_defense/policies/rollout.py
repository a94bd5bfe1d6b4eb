"""The rollout: a policy drives a batch of games to the end."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from perimeter_defense.policies.base import Policy
from perimeter_defense.sim.game import Game, GameConfig, apply_overrides
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.outcome import GameResult, Snapshot
from perimeter_defense.sim.perception import PerceptionConfig
from perimeter_defense.sim.scenarios import Scenario


def play(
    scenario: Scenario,
    policy: Policy,
    config: GameConfig = GameConfig(),
    perception: PerceptionConfig = PerceptionConfig(),
    seed: int = 0,
    record: bool = False,
    record_every: int = 1,
    progress: bool = False,
    on_decision: Callable[[Game, np.ndarray], None] | None = None,
) -> GameResult:
    """Play a batch of games to the end with one policy.

    Args:
        scenario: initial configurations (``B`` games).
        policy: the defenders' policy (see :mod:`perimeter_defense.policies.registry`).
        config: rules.
        perception: sensing and communication.
        seed: seed of the policy's own randomness (the random policy).
        record: keep snapshots of game 0 for pictures.
        record_every: keep one snapshot every this many steps.
        progress: show a progress bar over simulated time.
        on_decision: called with the game and the targets after every decision of the
            policy (measurements such as :mod:`perimeter_defense.experiments.pursuit`).
    """
    if scenario.overrides:
        config = apply_overrides(config, scenario.overrides)
    game = Game(scenario, config, perception)
    policy.reset(game, np.random.default_rng(seed))
    history: list[Snapshot] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(game.t_max, 2), unit="s", desc=f"{policy.name}", leave=False)

    def keep(game: Game, targets: np.ndarray) -> None:
        if int(game.steps[0]) % record_every == 0:
            history.append(game.snapshot(targets))

    def show(game: Game) -> None:
        assert bar is not None
        bar.n = round(float(game.time.max()), 2)
        bar.refresh()

    targets = run(
        game,
        policy,
        config.replan_every,
        on_decision=on_decision,
        on_step=keep if record else None,
        on_moved=show if bar is not None else None,
    )
    if bar is not None:
        bar.close()
    if record:
        history.append(game.snapshot(targets))
    return game.result(history)
