"""The interface every defender policy implements."""

from __future__ import annotations

import numpy as np

from perimeter_defense.sim.game import Game


class Policy:
    """Base class: ``reset`` once per batch, then ``act`` at every planning step."""

    name = "policy"
    centralised = False
    """Decides from the whole game state (the expert and its variants): no defender could run
    it alone, so no hand negotiation applies to it."""

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        """Prepare for a new batch of games; ``rng`` is the policy's only source of randomness."""
        self.rng = rng

    def act(self, game: Game) -> np.ndarray:
        """``(B, N)`` target intruder index of each defender, ``-1`` to hold."""
        raise NotImplementedError
