"""Shared fixtures: small seeded scenarios."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

# the property and fuzz tests draw the same examples on every run: a suite that passes once
# passes again (explore with HYPOTHESIS_PROFILE=explore, which draws fresh ones)
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def random_pairs(rng: np.random.Generator, n: int, radius: float = 1.0, r_max: float = 7.0):
    """``n`` random defender-intruder pairs: defenders uniform on the dome, intruders outside."""
    defenders = np.stack([rng.uniform(-np.pi, np.pi, n), np.arcsin(rng.uniform(0, 1, n))], -1)
    r = radius * rng.uniform(1.0 + 1e-6, r_max, n)
    a = rng.uniform(-np.pi, np.pi, n)
    intruders = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    return defenders, intruders


def game_rows(game) -> dict[str, np.ndarray]:
    """Every array of ``game`` and of its quadrotor vehicles that holds one row per game, by
    name, shaped ``(B, ...)``; found from the attributes, so a field added later is compared
    too. Vehicle arrays hold one row per vehicle and are regrouped by game."""
    b, n = game.defender_alive.shape
    owners = {"": game} if game.vehicles is None else {"": game, "vehicles.": game.vehicles}
    rows = {}
    for prefix, owner in owners.items():
        for name, value in vars(owner).items():
            if not isinstance(value, np.ndarray):
                continue
            if value.shape[:1] == (b,):
                rows[prefix + name] = value
            elif value.shape[:1] == (b * n,):
                rows[prefix + name] = value.reshape(b, n, *value.shape[1:])
    return rows
