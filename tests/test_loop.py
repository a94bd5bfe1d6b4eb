"""The one game loop (sim/loop.py): when it decides, what its hooks see, when it stops."""

from __future__ import annotations

import numpy as np

from perimeter_defense.policies.baselines import GreedyPolicy
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.scenarios import sample_scenario


class Holding:
    """Every defender holds; the steps at which it was asked are kept."""

    def __init__(self) -> None:
        self.asked: list[int] = []

    def act(self, game: Game) -> np.ndarray:
        self.asked.append(int(game.steps.max()))
        return np.full(game.defender_alive.shape, -1, dtype=np.int64)


def test_decides_at_the_start_then_every_few_steps_and_after_each_event():
    game = Game(sample_scenario(4, seed=0), GameConfig(t_max=0.6))
    actor = Holding()
    events: list[int] = []
    run(game, actor, 7, on_moved=lambda g: events.append(int(g.steps.max())))
    expected, since, replan = [], 0, True
    for step in range(int(game.steps.max())):
        if replan or since >= 7:
            expected.append(step)
            since = 0
        since += 1
        replan = False  # holding defenders catch nobody before 0.6 s at this seed
    assert actor.asked == expected == [0, 7, 14, 21, 28, 35, 42, 49, 56]
    assert events == list(range(1, 61))


def test_hooks_see_the_targets_in_force_and_until_stops_early():
    game = Game(sample_scenario(6, seed=1))
    greedy = GreedyPolicy()
    greedy.reset(game, np.random.default_rng(1))
    seen: list[tuple[str, int, np.ndarray]] = []
    last = run(
        game,
        greedy,
        5,
        on_state=lambda g, t: seen.append(("state", int(g.steps.max()), t.copy())),
        on_decision=lambda g, t: seen.append(("decision", int(g.steps.max()), t.copy())),
        on_step=lambda g, t: seen.append(("step", int(g.steps.max()), t.copy())),
        until=lambda g: int(g.steps.max()) >= 12,
    )
    assert int(game.steps.max()) == 12
    assert seen[0][0] == "state" and (seen[0][2] == -1).all()  # nothing decided yet
    assert [kind for kind, step, _ in seen[:3]] == ["state", "decision", "step"]
    decided = {step: t for kind, step, t in seen if kind == "decision"}
    for kind, step, targets in seen:
        if kind == "step":  # the games follow the last decision
            latest = max(s for s in decided if s <= step)
            np.testing.assert_array_equal(targets, decided[latest])
    np.testing.assert_array_equal(last, decided[max(decided)])
