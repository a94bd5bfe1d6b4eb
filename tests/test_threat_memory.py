"""Remembered threat searches (sim/threat_memory.py) answer as the search does, every time."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense.policies.registry import make_policy
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.scenarios import sample_scenario
from perimeter_defense.sim.spatial import threat_argmin
from perimeter_defense.sim.threat_memory import ThreatMemory


def _random_state(rng, b, n, m, radius):
    defenders = np.stack(
        [rng.uniform(-np.pi, np.pi, (b, n)), rng.uniform(0.0, np.pi / 2, (b, n))], axis=-1
    )
    defenders[:, 1] = defenders[:, 0]  # an exact tie: two defenders at one point
    r = radius * rng.uniform(1.02, 3.0, (b, m))
    psi = rng.uniform(-np.pi, np.pi, (b, m))
    intruders = np.stack([r * np.cos(psi), r * np.sin(psi)], axis=-1)
    return defenders, intruders


def _walk(rng, defenders, intruders, radius, step):
    """Agents move up to ``step`` metres; now and then one jumps anywhere."""
    d = defenders.copy()
    d[..., 0] += rng.uniform(-step, step, d.shape[:-1]) / radius
    d[..., 1] = np.clip(d[..., 1] + rng.uniform(-step, step, d.shape[:-1]) / radius, 0, np.pi / 2)
    a = intruders + rng.uniform(-step, step, intruders.shape)
    jump = rng.random(a.shape[:-1]) < 0.01
    a[jump] *= rng.uniform(0.6, 1.4, (int(jump.sum()), 1))
    r = np.hypot(a[..., 0], a[..., 1])
    a *= np.maximum(r, 1.01 * radius)[..., None] / r[..., None]  # stay outside the perimeter
    hop = rng.random(d.shape[:-1]) < 0.005
    d[hop, 0] = rng.uniform(-np.pi, np.pi, int(hop.sum()))
    return d, a


@pytest.mark.parametrize("seed", range(6))
def test_recall_equals_search_under_any_motion(seed):
    rng = np.random.default_rng(seed)
    b, n, m = 2, int(rng.integers(5, 40)), int(rng.integers(5, 40))
    radius = float(rng.uniform(1.0, 4.0))
    nu = float(rng.choice([0.6, 1.0]))
    defenders, intruders = _random_state(rng, b, n, m, radius)
    alive = np.ones((b, n), dtype=bool)
    memory = ThreatMemory(skin=float(rng.uniform(0.05, 1.0)), kept=int(rng.integers(2, 12)))
    for _ in range(80):
        rows = rng.random((b, m)) < 0.8
        expected, value = threat_argmin(defenders, intruders, alive, rows, radius, nu)
        got, got_value = memory.query(defenders, intruders, alive, rows, radius, nu)
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(got_value, value)
        defenders, intruders = _walk(rng, defenders, intruders, radius, float(rng.uniform(0, 0.1)))
        alive &= rng.random(alive.shape) > 0.02
        if rng.random() < 0.05:
            alive[:] = True  # a reset: everyone back
    assert memory.recalled > 0


def test_faster_intruders_are_always_searched():
    rng = np.random.default_rng(7)
    defenders, intruders = _random_state(rng, 1, 12, 12, 2.0)
    alive = np.ones((1, 12), dtype=bool)
    rows = np.ones((1, 12), dtype=bool)
    memory = ThreatMemory()
    for _ in range(3):
        got, _ = memory.query(defenders, intruders, alive, rows, 2.0, 1.5)
        expected, _ = threat_argmin(defenders, intruders, alive, rows, 2.0, 1.5)
        np.testing.assert_array_equal(got, expected)
    assert memory.recalled == 0


@pytest.mark.parametrize(
    ("n", "seed", "policy", "replan"),
    [
        (30, 1, "greedy", 1),
        (40, 2, "random", 1),
        (60, 3, "greedy", 10),
        (25, 4, "random", 5),
    ],
)
def test_games_with_memory_equal_the_reference(n, seed, policy, replan):
    scenario = sample_scenario(n, seed=seed)
    config = GameConfig(replan_every=replan)
    reference, remembered = Game(scenario, config), Game(scenario, config)
    chooser = make_policy(policy)
    chooser.reset(reference, np.random.default_rng(seed))
    steps = 0
    while not reference.done.all():
        if steps % replan == 0:
            targets = chooser.act(reference)
            opponents = reference.intruder_opponents(targets, method="dense")
            np.testing.assert_array_equal(
                remembered.intruder_opponents(targets, method="sparse"), opponents
            )
        reference.step(targets, opponents)
        remembered.step(targets, opponents)
        steps += 1
    np.testing.assert_array_equal(remembered.outcome, reference.outcome)
    assert remembered.threats.recalled > 0
