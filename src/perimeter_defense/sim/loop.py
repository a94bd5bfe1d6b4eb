"""The game loop: a policy drives a batch of games to the end, the one place this is written.

A decision is taken at the first step, then every ``every`` steps and at every step after an
event (a capture or an intrusion); the intruders pick their opponents at each decision and
keep them until the next. Whoever needs to see the games (a recorder of snapshots, a
collector of training states, a progress bar, a measurement) passes a hook instead of
writing its own loop: :func:`~perimeter_defense.policies.rollout.play`, the DAgger
collection and the dataset rollouts all run here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from perimeter_defense.sim.game import Game

#: A hook on the game and the targets in force.
Hook = Callable[[Game, np.ndarray], None]


class Actor(Protocol):
    """Anything that gives every defender a target: ``act(game) -> (B, N)`` intruder indices,
    ``-1`` to hold (a policy of :mod:`perimeter_defense.policies`)."""

    def act(self, game: Game) -> np.ndarray: ...


def run(
    game: Game,
    actor: Actor,
    every: int,
    *,
    on_state: Hook | None = None,
    on_decision: Hook | None = None,
    on_step: Hook | None = None,
    on_moved: Callable[[Game], None] | None = None,
    until: Callable[[Game], bool] | None = None,
) -> np.ndarray:
    """Play ``game`` until every game of the batch is over (or ``until(game)`` holds).

    Args:
        game: the games, at their start or anywhere after.
        actor: decides the targets (its ``reset`` is the caller's business).
        every: steps between decisions when nothing happens (an event forces one sooner).
        on_state: at the start of each step, before any decision, with the targets in force
            (the last decision's; ``-1`` before the first).
        on_decision: right after each decision, with its targets.
        on_step: just before the games move, with the targets they follow.
        on_moved: just after the games moved.
        until: checked at the start of each step; true ends the loop early.

    Returns:
        the targets in force when the loop ended.
    """
    targets = np.full(game.defender_alive.shape, -1, dtype=np.int64)
    opponents = None
    replan, since = True, 0
    while not game.done.all() and (until is None or not until(game)):
        if on_state is not None:
            on_state(game, targets)
        if replan or since >= every:
            targets = actor.act(game)
            opponents = game.intruder_opponents(targets)
            since = 0
            if on_decision is not None:
                on_decision(game, targets)
        if on_step is not None:
            on_step(game, targets)
        event = game.step(targets, opponents)
        since += 1
        replan = bool(event.any())
        if on_moved is not None:
            on_moved(game)
    return targets
