"""The decentralised references local-matching and component-matching: the expert's matching
on each defender's local information, fast path against the obvious one."""

from __future__ import annotations

import csv
import runpy
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.expert import ExpertPolicy
from perimeter_defense.policies.local_matching import (
    LocalMatchingPolicy,
    assign_rows,
    greedy_assignment,
    heard_defenders,
    local_greedy,
    local_matching,
    local_matching_reference,
)
from perimeter_defense.policies.registry import make_policy, policy_spec
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.perception import PerceptionConfig, forced_path
from perimeter_defense.sim.scenarios import Scenario, sample_scenario

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "local_reference_study.py"


def _mid_game(n: int, m: int, seed: int, games: int, steps: int, **perception) -> Game:
    """A batch of games some steps in (so some agents are dead), played by greedy."""
    game = Game(
        sample_scenario(n, m, seed=seed, games=games), perception=PerceptionConfig(**perception)
    )
    policy = make_policy("greedy")
    policy.reset(game, np.random.default_rng(seed))
    for _ in range(steps):
        game.step(policy.act(game))
    return game


def test_the_compiled_assignment_is_scipy_s(rng):
    for shape in [(1, 1), (1, 5), (5, 1), (4, 4), (3, 8), (8, 3), (20, 45)]:
        for _ in range(10):
            cost = rng.normal(size=shape)
            cols = assign_rows(cost)
            rows = np.flatnonzero(cols >= 0)
            assert rows.size == min(shape) and np.unique(cols[rows]).size == rows.size
            r, c = linear_sum_assignment(cost)
            assert cost[rows, cols[rows]].sum() == pytest.approx(cost[r, c].sum(), abs=1e-9)


def test_heard_defenders_counts_hops():
    chain = np.zeros((5, 5))
    for i in range(4):
        chain[i, i + 1] = chain[i + 1, i] = 1
    assert heard_defenders(chain, 0, 0).tolist() == [0]
    assert heard_defenders(chain, 2, 1).tolist() == [1, 2, 3]
    assert heard_defenders(chain, 0, 3).tolist() == [0, 1, 2, 3]
    assert heard_defenders(chain, 4, None).tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("intruders", ["candidates", "sensed"])
@pytest.mark.parametrize(
    "n, m, seed, steps, perception",
    [
        (4, 4, 0, 0, {}),
        (8, 11, 1, 0, {"n_intruder_features": 3}),
        (12, 9, 2, 150, {"communication_range": 0.6}),
        (20, 20, 3, 250, {"hops": 1}),
        (25, 25, 4, 100, {"communication_range": 2.0, "hops": 2}),
    ],
)
def test_fast_and_slow_paths_agree_on_random_games(n, m, seed, steps, perception, intruders):
    game = _mid_game(n, m, seed, 3, steps, **perception)
    for hops in (0, game.perception_config.hops, None):
        fast = local_matching(game, hops, intruders)
        assert np.array_equal(fast, local_matching_reference(game, hops, intruders))
    assert (fast >= 0).any()


def test_fast_and_slow_paths_agree_on_the_sparse_perception_path():
    game = _mid_game(40, 40, 5, 2, 200)
    with forced_path("sparse"):
        game._cache.clear()
        fast = local_matching(game, 3)
    assert np.array_equal(fast, local_matching_reference(game, 3))


def _everyone_hears_everyone(n: int, m: int, hops: int = 1) -> PerceptionConfig:
    return PerceptionConfig(
        field_of_view=2 * np.pi,
        n_intruder_features=m,
        n_defender_features=n,
        communication_range=100.0,
        hops=hops,
    )


@pytest.mark.parametrize("name", ["local-matching", "component-matching"])
def test_it_is_the_expert_when_every_defender_hears_every_defender(name):
    n, m = 9, 11
    game = _mid_game(n, m, 7, 4, 120, **vars(_everyone_hears_everyone(n, m)))
    assert np.array_equal(make_policy(name).act(game), ExpertPolicy().act(game))
    # and so whole games are the expert's, step for step
    scenario = sample_scenario(n, m, seed=8, games=2)
    rules = GameConfig(replan_every=10)
    perception = _everyone_hears_everyone(n, m)
    ours = play(scenario, make_policy(name), rules, perception)
    expert = play(scenario, make_policy("expert"), rules, perception)
    assert np.array_equal(ours.captures, expert.captures)
    assert np.array_equal(ours.steps, expert.steps)
    assert np.array_equal(ours.captured_by, expert.captured_by)


def _moved(game: Game, who: int, where: np.ndarray) -> Game:
    """The same state with defender ``who`` of game 0 at ``where``."""
    defenders = game.defenders.copy()
    defenders[0, who] = where
    moved = Game(
        Scenario(game.radius, defenders, game.intruders.copy()), perception=game.perception_config
    )
    moved.defender_alive = game.defender_alive.copy()
    moved.intruder_alive = game.intruder_alive.copy()
    return moved


@pytest.mark.parametrize("scope", ["khop", "component"])
def test_a_defender_s_choice_ignores_defenders_it_does_not_hear(scope):
    """Moving a defender outside a defender's K hops (its heard set unchanged) never changes
    that defender's choice; the expert's choices do change with such moves."""
    rng = np.random.default_rng(11)
    game = _mid_game(40, 40, 9, 1, 60, communication_range=0.8)
    policy = LocalMatchingPolicy(scope=scope)
    hops = game.perception_config.hops if scope == "khop" else None
    before = policy.act(game)[0]
    expert_before = ExpertPolicy().act(game)[0]
    checked = expert_moved = 0
    for who in rng.choice(40, size=8, replace=False):
        where = np.array([rng.uniform(-np.pi, np.pi), np.arcsin(rng.uniform(0, 1))])
        moved = _moved(game, int(who), where)
        after = policy.act(moved)[0]
        expert_after = ExpertPolicy().act(moved)[0]
        adj_before, adj_after = game.observation().adjacency[0], moved.observation().adjacency[0]
        for i in np.flatnonzero(game.defender_alive[0]):
            heard = heard_defenders(adj_before, int(i), hops)
            if who in heard or not np.array_equal(heard, heard_defenders(adj_after, int(i), hops)):
                continue
            assert after[i] == before[i]
            checked += 1
            expert_moved += int(expert_after[i] != expert_before[i])
    assert checked > 100
    assert expert_moved > 0


def test_a_defender_s_choice_ignores_intruders_no_heard_defender_perceives():
    game = _mid_game(30, 30, 12, 1, 0)
    obs = game.observation()
    before = local_matching(game, 3)[0]
    far = np.flatnonzero(game.intruder_alive[0])
    intruders = game.intruders.copy()
    intruders[0, far[0]] = intruders[0, far[0]] * 1.05  # a little farther out
    moved = Game(Scenario(game.radius, game.defenders.copy(), intruders))
    after = local_matching(moved, 3)[0]
    obs_moved = moved.observation()
    checked = 0
    for i in range(30):
        heard = heard_defenders(obs.adjacency[0], i, 3)
        pooled = set(obs.candidates[0, heard][obs.candidate_mask[0, heard]].tolist())
        pooled_moved = set(
            obs_moved.candidates[0, heard][obs_moved.candidate_mask[0, heard]].tolist()
        )
        if far[0] in pooled | pooled_moved or pooled != pooled_moved:
            continue
        assert after[i] == before[i]
        checked += 1
    assert checked > 0


def test_component_matching_is_one_to_one_within_a_component():
    game = _mid_game(60, 60, 13, 2, 0)
    targets = make_policy("component-matching").act(game)
    for g in range(2):
        adjacency = game.observation().adjacency[g]
        for i in range(60):
            members = heard_defenders(adjacency, i, None)
            picks = targets[g, members]
            picks = picks[picks >= 0]
            assert picks.size == np.unique(picks).size


def test_registered_as_local_references():
    for name in ("local-matching", "component-matching"):
        spec = policy_spec(name)
        assert spec.information == "local" and not spec.learned and spec.replan_every == 10
        assert spec.negotiable and make_policy(name).name == name
    assert make_policy("local-matching+negotiate").name == "local-matching+negotiate"
    with pytest.raises(PerimeterDefenseError, match="scope"):
        LocalMatchingPolicy(scope="galaxy")
    with pytest.raises(PerimeterDefenseError, match="intruders"):
        LocalMatchingPolicy(intruders="all")
    with pytest.raises(PerimeterDefenseError, match="solver"):
        LocalMatchingPolicy(solver="auction")
    spec = policy_spec("greedy-matching")
    assert spec.information == "local" and spec.negotiable and spec.replan_every == 10
    assert make_policy("greedy-matching").name == "greedy-matching"


def greedy_by_hand(payoffs):
    """The lowest remaining pair, again and again, with Python's min."""
    out = [-1] * payoffs.shape[0]
    left = {(i, j) for i, j in zip(*np.nonzero(np.isfinite(payoffs)))}
    while left:
        i, j = min(left, key=lambda ij: (payoffs[ij], ij))
        out[i] = j
        left = {(a, b) for a, b in left if a != i and b != j}
    return out


@pytest.mark.parametrize("seed", range(8))
def test_greedy_assignment_takes_the_lowest_remaining_pair_each_time(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 7, size=2)
    payoffs = rng.normal(size=(n, m)).round(1)  # ties too
    payoffs[rng.random((n, m)) < 0.3] = np.inf
    assert greedy_assignment(payoffs).tolist() == greedy_by_hand(payoffs)


@pytest.mark.parametrize(
    "n, m, seed, games, steps",
    [(6, 6, 0, 2, 0), (12, 9, 1, 1, 30), (30, 30, 2, 2, 60), (25, 40, 3, 1, 90)],
)
def test_greedy_matching_equals_its_slow_reference(n, m, seed, games, steps):
    game = _mid_game(n, m, seed, games, steps)
    want = local_matching_reference(game, 3, "candidates", greedy_assignment)
    assert local_greedy(game, 3).tolist() == want.tolist()


def test_greedy_matching_is_the_greedy_assignment_when_every_defender_hears_every_defender():
    # one game where the communication range joins the whole team within one hop
    scenario = sample_scenario(6, seed=3)
    game = Game(
        scenario,
        perception=PerceptionConfig(
            communication_range=100.0, hops=1, n_defender_features=5, n_intruder_features=6
        ),
    )
    want = greedy_assignment(game.payoffs()[0])
    assert make_policy("greedy-matching").act(game)[0].tolist() == want.tolist()


@pytest.mark.parametrize(
    "name",
    ["local-matching", "component-matching", "local-matching+negotiate", "greedy-matching"],
)
def test_whole_games_play_to_the_end(name):
    scenario = sample_scenario(10, seed=4, games=2)
    result = play(scenario, make_policy(name), GameConfig(replan_every=10), seed=4)
    assert (result.captures + result.intrusions + result.unresolved == 10).all()
    assert result.captures.sum() > 0


def test_a_defender_without_intruders_holds():
    game = _mid_game(6, 6, 14, 1, 0)
    game.intruder_alive[:] = False
    assert (local_matching(game, 3) == -1).all()
    game = Game(replace(sample_scenario(4, seed=1), intruders=np.zeros((1, 0, 2))))
    assert (local_matching(game, 3) == -1).all()


def test_evaluate_plays_it_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "evaluate",
            "--policies",
            "local-matching,component-matching,local-matching+negotiate",
            "--sizes",
            "4",
            "--trials",
            "1",
            "--workers",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {
        "local-matching",
        "component-matching",
        "local-matching+negotiate",
    }
    assert {r["replan_every"] for r in rows} == {"10"}
    assert "local-matching" in capsys.readouterr().out


def test_the_study_script_writes_its_table(monkeypatch, tmp_path):
    from perimeter_defense.policies import registry

    # the script registers its own variants: they must not outlive this test
    monkeypatch.setattr(registry, "POLICIES", dict(registry.POLICIES))
    md, table = tmp_path / "local.md", tmp_path / "local.csv"
    argv = ["--sizes", "4:2", "--seed", "30000", "--out", str(tmp_path / "runs")]
    argv += ["--markdown", str(md), "--csv", str(table)]
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), *argv])
    runpy.run_path(str(SCRIPT), run_name="__main__")
    text = md.read_text()
    assert "| local-matching |" in text and "| random |" in text
    assert "pursued by 2+" in text
    with open(table) as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} >= {"local-matching", "component-matching", "expert"}
    assert all(int(r["games"]) == 2 for r in rows)
