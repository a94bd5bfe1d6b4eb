"""Duplicate pursuit: how often two or more defenders chase the same intruder.

A defender that pursues an intruder another defender already pursues is wasted unless it wins
the race: captures are one-to-one (a capture consumes both agents), so every extra pursuer of
one intruder is a defender that cannot catch anybody else meanwhile. Measured at every decision
of a policy, over whole games.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from perimeter_defense.policies.registry import make_policy, policy_spec
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario


def pursuit_counts(targets: np.ndarray, n_intruders: int) -> tuple[int, int, int]:
    """``(pursuing defenders, pursued intruders, intruders with >= 2 pursuers)`` of one
    game's targets ``(N,)`` (``-1``: no target)."""
    chosen = targets[targets >= 0]
    pursuers = np.bincount(chosen, minlength=n_intruders)
    return int(chosen.size), int((pursuers > 0).sum()), int((pursuers > 1).sum())


@dataclass
class PursuitTally:
    """Sums of :func:`pursuit_counts` over the decisions of a batch of games."""

    defenders: int = 0
    intruders: int = 0
    duplicated: int = 0
    switches: int = 0
    """Decisions where a defender left a target that is still alive for another one."""
    _previous: np.ndarray | None = None

    def __call__(self, game: Game, targets: np.ndarray) -> None:
        m = game.intruders.shape[1]
        live = game.defender_alive & ~game.done[:, None]
        for k in np.flatnonzero(~game.done):
            d, i, dup = pursuit_counts(np.where(live[k], targets[k], -1), m)
            self.defenders += d
            self.intruders += i
            self.duplicated += dup
        if self._previous is not None and self._previous.shape == targets.shape:
            prev = self._previous
            still = (prev >= 0) & np.take_along_axis(game.intruder_alive, np.maximum(prev, 0), 1)
            self.switches += int((live & still & (targets >= 0) & (targets != prev)).sum())
        self._previous = targets.copy()

    @property
    def duplicate_fraction(self) -> float:
        """Of the intruders pursued at a decision, the fraction pursued by two or more."""
        return self.duplicated / max(self.intruders, 1)

    @property
    def switch_fraction(self) -> float:
        """Of the pursuing defenders' decisions, the fraction that leave a live target."""
        return self.switches / max(self.defenders, 1)


def duplicate_pursuit(
    policy: str,
    n: int,
    games: int,
    seed: int,
    rules: Rules | None = None,
    checkpoint: str | None = None,
) -> dict:
    """The duplicate-pursuit fraction of ``policy`` over ``games`` paired N-vs-N games
    (seeds ``seed``...), one game at a time as ``evaluate`` plays them, with their captures."""
    rules = rules if rules is not None else Rules()
    spec = policy_spec(policy)
    game_rules = replace(rules.game, replan_every=spec.replan_every)
    fractions, caught = [], []
    total = PursuitTally()
    for t in range(games):
        tally = PursuitTally()
        options: dict[str, Any] = {"checkpoint": checkpoint} if checkpoint else {}
        scenario = sample_scenario(n, seed=seed + t, config=rules.scenario)
        result = play(
            scenario,
            make_policy(policy, **options),
            game_rules,
            rules.perception,
            seed=seed + t,
            on_decision=tally,
        )
        fractions.append(tally.duplicate_fraction)
        caught.append(float(result.captures[0]) / n)
        total.defenders += tally.defenders
        total.intruders += tally.intruders
        total.duplicated += tally.duplicated
        total.switches += tally.switches
    return {
        "policy": policy,
        "team_size": n,
        "games": games,
        "seed": seed,
        "duplicate_fraction": total.duplicate_fraction,
        "duplicate_fraction_per_game": fractions,
        "switch_fraction": total.switch_fraction,
        "fraction_caught_per_game": caught,
    }


def candidate_sharing(n: int, seed: int = 0, hops: int | None = None) -> dict[str, float]:
    """How many defenders share each candidate intruder at the start of an N-vs-N game, and
    how many of those competitors can hear each other within ``hops`` (default the
    perception's ``K``) over the communication graph: the conflicts messages can settle.

    Returns ``defenders_per_candidate`` (mean over intruders that are somebody's candidate),
    ``candidate_intruders`` (how many are) and ``pairs_within_hops`` (the share of pairs of
    defenders sharing a candidate that lie within ``hops`` of each other).
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import shortest_path

    game = Game(sample_scenario(n, seed=seed))
    obs = game.observation()
    hops = game.perception_config.hops if hops is None else hops
    cand, mask = obs.candidates[0], obs.candidate_mask[0]
    i, k = np.nonzero(obs.neighbour_mask[0])
    j = obs.neighbours[0][i, k]
    graph = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    dist = shortest_path(graph.tocsr(), directed=False, unweighted=True)
    sizes, near = [], []
    for intruder in np.unique(cand[mask]):
        who = np.flatnonzero(((cand == intruder) & mask).any(-1))
        sizes.append(who.size)
        if who.size > 1:
            sub = dist[np.ix_(who, who)][np.triu_indices(who.size, 1)]
            near.append(float(np.mean(sub <= hops)))
    return {
        "defenders_per_candidate": float(np.mean(sizes)) if sizes else 0.0,
        "candidate_intruders": float(len(sizes)),
        "pairs_within_hops": float(np.mean(near)) if near else float("nan"),
    }
