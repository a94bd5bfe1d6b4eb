"""Defender policies behind one interface and one registry (GAME.md section 6).

A policy maps the state of a batch of games to one target intruder per defender, ``-1`` for
none. Policies are looked up by name with :func:`make_policy`; the CLI, the evaluator, the
environment and the tests all read :data:`POLICIES`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import PerimeterDefenseError
from .expert import expert_assignment
from .game import Game
from .perception import khop_perceived


class Policy:
    """Base class: ``reset`` once per batch, then ``act`` at every planning step."""

    name = "policy"

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        """Prepare for a new batch of games; ``rng`` is the policy's only source of randomness."""
        self.rng = rng

    def act(self, game: Game) -> np.ndarray:
        """``(B, N)`` target intruder index of each defender, ``-1`` to hold."""
        raise NotImplementedError


class ExpertPolicy(Policy):
    """Centralised maximum matching with full information (seed eq. 5)."""

    name = "expert"

    def act(self, game: Game) -> np.ndarray:
        # only pairs that can be negative matter to the matching (seed eq. 5)
        p = game.negative_payoffs()
        targets = np.full(p.shape[:2], -1, dtype=np.int64)
        for k in range(game.batch):  # one linear assignment per game
            targets[k] = expert_assignment(p[k])
        return targets


class GreedyPolicy(Policy):
    """Each defender takes the lowest-payoff intruder perceived within K hops (seed section 5.3.1).

    No intentions are shared, so several defenders may chase the same intruder.
    """

    name = "greedy"

    def act(self, game: Game) -> np.ndarray:
        reach = khop_perceived(game.observation(), game.perception_config.hops)
        best, _ = game.lowest_payoff(reach, over="intruders")
        return best


class RandomPolicy(Policy):
    """Each defender picks uniformly among the intruders perceived within K hops, and keeps its
    pick while that intruder is alive and still among its candidates."""

    name = "random"

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        super().reset(game, rng)
        self.picks = np.full(game.defender_alive.shape, -1, dtype=np.int64)

    def act(self, game: Game) -> np.ndarray:
        reach = khop_perceived(game.observation(), game.perception_config.hops)
        b, n, m = reach.shape
        if m == 0:
            return np.full((b, n), -1, dtype=np.int64)
        keys = np.where(reach, self.rng.random(reach.shape), -1.0)
        fresh = np.argmax(keys, axis=-1)
        has = reach.any(axis=-1)
        bi, ni = np.indices((b, n))
        keep = (self.picks >= 0) & reach[bi, ni, np.maximum(self.picks, 0)]
        self.picks = np.where(keep, self.picks, np.where(has, fresh, -1))
        return self.picks.copy()


PolicyFactory = Callable[..., Policy]

#: Policies by name. Learned policies register themselves when :mod:`perimeter_defense.learned`
#: is importable (it needs PyTorch).
POLICIES: dict[str, PolicyFactory] = {
    "expert": ExpertPolicy,
    "greedy": GreedyPolicy,
    "random": RandomPolicy,
}


def register_policy(name: str, factory: PolicyFactory) -> None:
    """Add a policy to the registry under ``name``."""
    POLICIES[name] = factory


def policy_names() -> list[str]:
    """Every registered policy, learned ones included."""
    _load_learned()
    return list(POLICIES)


def make_policy(name: str, **options: Any) -> Policy:
    """Build the policy registered as ``name``; ``options`` go to its constructor."""
    _load_learned()
    if name not in POLICIES:
        raise PerimeterDefenseError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
    try:
        return POLICIES[name](**options)
    except TypeError as exc:
        raise PerimeterDefenseError(f"bad options for policy {name!r}: {exc}") from None


def _load_learned() -> None:
    try:
        importlib.import_module(f"{__package__}.learned")  # registers gnn and mlp
    except ModuleNotFoundError as exc:  # only a missing module, never a bug inside it
        if exc.name not in ("torch", f"{__package__}.learned"):
            raise
