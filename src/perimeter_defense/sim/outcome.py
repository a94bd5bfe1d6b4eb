"""What a game leaves behind: each intruder's outcome, the result of a batch of games and the
recorded instants the pictures draw."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Outcome of an intruder (``Game.outcome``): still playing, captured, breached the perimeter,
#: or still playing when the game stopped.
ACTIVE, CAPTURED, INTRUDED, UNRESOLVED = 0, 1, 2, 3


@dataclass
class GameResult:
    """Outcome of a batch of games.

    Shapes:
        captures, intrusions, unresolved, steps: ``(B,)`` int; time: ``(B,)`` float;
        outcome: ``(B, M)`` (``CAPTURED``, ``INTRUDED`` or ``UNRESOLVED``);
        captured_by: ``(B, M)`` defender index or ``-1``; final positions as in :class:`Game`.
    """

    captures: np.ndarray
    intrusions: np.ndarray
    unresolved: np.ndarray
    steps: np.ndarray
    time: np.ndarray
    outcome: np.ndarray
    captured_by: np.ndarray
    defenders: np.ndarray
    intruders: np.ndarray
    radius: float
    history: list[Snapshot] = field(default_factory=list)
    tracking: dict[str, Any] = field(default_factory=dict)
    """dynamics, max/mean tracking error (m) and dome violations (sim.quadrotor)."""

    def summary(self) -> dict[str, object]:
        """Totals over the batch and one entry per game, JSON-ready."""
        per_game = [
            {
                "captures": int(self.captures[k]),
                "intrusions": int(self.intrusions[k]),
                "unresolved": int(self.unresolved[k]),
                "steps": int(self.steps[k]),
                "time": float(self.time[k]),
            }
            for k in range(len(self.captures))
        ]
        return {
            "captures": int(self.captures.sum()),
            "intrusions": int(self.intrusions.sum()),
            "unresolved": int(self.unresolved.sum()),
            "steps": int(self.steps.sum()),
            "time": float(self.time.sum()),
            **self.tracking,
            "games": per_game,
        }


@dataclass
class Snapshot:
    """One recorded instant of game 0 of a batch, for pictures and animations."""

    time: float
    defenders: np.ndarray
    intruders: np.ndarray
    defender_alive: np.ndarray
    intruder_alive: np.ndarray
    breaching: np.ndarray
    """``(M,)`` azimuth of each intruder's current breaching point (NaN when it has none)."""
    defender_targets: np.ndarray
    vehicles: np.ndarray | None = None
    """``(N, 3)`` true positions of quadrotor defenders (None for point defenders)."""
