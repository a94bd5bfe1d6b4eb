"""Decentralised baselines ``greedy`` and ``random`` (rules section 6, paper section 5.3.1).

Both choose among the intruders a defender perceives itself or through its ``K``-hop
neighbours (``view="k-hop"``: the ``N_A^f`` nearest sensed intruders of each, the paper's
expanded perception), or, as ``greedy-wide`` and ``random-wide`` (``view="wide"``), among
every intruder the defender senses itself: the view the learned ``gnn`` is given, so each
comparison can give both sides the same information; or, as ``greedy-azimuth`` and
``random-azimuth`` (``view="azimuth"``), among the defender's ``N_A^f`` sensed intruders
nearest its azimuth (the candidates of a ``gnn`` trained with ``--candidates azimuth``).
Neither shares intentions.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.perception import (
    SPARSE_PERCEPTION_ABOVE,
    candidate_matrix,
    khop_perceived,
    khop_reach,
    sparse_path,
    with_candidates,
)

#: Pairs per game above which ``random`` draws one key per reachable pair instead of one per
#: pair of the whole team: the same distribution, another stream (so results up to it,
#: N = 128 against 128 intruders, are those of the dense draw).
RANDOM_DENSE_PAIRS = 128 * 128
#: What a baseline chooses among (see the module's docstring).
VIEWS = ("k-hop", "wide", "azimuth")


def _check_view(view: str) -> str:
    if view not in VIEWS:
        raise PerimeterDefenseError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    return view


def azimuth_lists(game: Game) -> sparse.csr_array:
    """Each defender's ``N_A^f`` sensed intruders nearest its azimuth, as a sparse ``(B N, M)``
    0/1 matrix."""
    obs = with_candidates(
        game.observation(),
        "azimuth",
        game.defenders,
        game.intruders,
        game.radius,
        game.defender_alive,
        game.intruder_alive,
        game.perception_config,
    )
    return candidate_matrix(obs, game.intruders.shape[1])


def sensed_lists(obs) -> sparse.csr_array:
    """Every intruder each defender senses, as a sparse ``(B N, M)`` 0/1 matrix."""
    b, n, m = obs.sensed.shape
    out = sparse.csr_array(obs.sensed.reshape(b * n, m).astype(np.float64))
    out.sort_indices()
    return out


class GreedyPolicy(Policy):
    """Each defender takes the lowest-payoff intruder perceived within K hops.

    No intentions are shared, so several defenders may chase the same intruder.
    """

    name = "greedy"

    def __init__(self, view: str = "k-hop") -> None:
        self.view = _check_view(view)

    def act(self, game: Game) -> np.ndarray:
        obs = game.observation()
        m = game.intruders.shape[1]
        if self.view == "wide":
            best, _ = game.lowest_payoff_lists(sensed_lists(obs))
            return best
        if self.view == "azimuth":
            best, _ = game.lowest_payoff_lists(azimuth_lists(game))
            return best
        if not sparse_path(obs.team_size * m, SPARSE_PERCEPTION_ABOVE):  # small: dense
            reach = khop_perceived(obs, game.perception_config.hops)
            best, _ = game.lowest_payoff(reach, over="intruders")
            return best
        best, _ = game.lowest_payoff_lists(khop_reach(obs, game.perception_config.hops, m))
        return best


class RandomPolicy(Policy):
    """Each defender picks uniformly among the intruders perceived within K hops, and keeps its
    pick while that intruder is alive and still among its candidates."""

    name = "random"

    def __init__(self, view: str = "k-hop") -> None:
        self.view = _check_view(view)

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        super().reset(game, rng)
        self.picks = np.full(game.defender_alive.shape, -1, dtype=np.int64)

    def act(self, game: Game) -> np.ndarray:
        obs = game.observation()
        b, n = game.defender_alive.shape
        m = game.intruders.shape[1]
        if m == 0:
            return np.full((b, n), -1, dtype=np.int64)
        if self.view == "wide":
            return self._act_sparse(sensed_lists(obs), b, n)
        if self.view == "azimuth":
            return self._act_sparse(azimuth_lists(game), b, n)
        if sparse_path(n * m, RANDOM_DENSE_PAIRS):
            return self._act_sparse(khop_reach(obs, game.perception_config.hops, m), b, n)
        reach = khop_perceived(obs, game.perception_config.hops)
        keys = np.where(reach, self.rng.random(reach.shape), -1.0)
        fresh = np.argmax(keys, axis=-1)
        has = reach.any(axis=-1)
        bi, ni = np.indices((b, n))
        keep = (self.picks >= 0) & reach[bi, ni, np.maximum(self.picks, 0)]
        self.picks = np.where(keep, self.picks, np.where(has, fresh, -1))
        return self.picks.copy()

    def _act_sparse(self, reach: sparse.csr_array, b: int, n: int) -> np.ndarray:
        # one uniform key per reachable pair (row-major), the pick is the row's largest key:
        # the same distribution as the dense draw, from a different stream
        counts = np.diff(reach.indptr)
        picks = self.picks.ravel()
        fresh = np.full(b * n, -1, dtype=np.int64)
        keep = np.zeros(b * n, dtype=bool)
        if reach.nnz:
            keys = self.rng.random(reach.nnz)
            rows = np.repeat(np.arange(b * n), counts)
            full = counts > 0
            top = np.maximum.reduceat(keys, reach.indptr[:-1][full])
            best = np.zeros(b * n)
            best[full] = top
            at = np.flatnonzero(keys == best[rows])
            at = at[np.r_[True, rows[at][1:] != rows[at][:-1]]]  # first maximum of each row
            fresh[rows[at]] = reach.indices[at]
            held = picks[rows] == reach.indices
            keep[rows[held]] = True
        keep &= picks >= 0
        self.picks = np.where(keep, picks, fresh).reshape(b, n)
        return self.picks.copy()
