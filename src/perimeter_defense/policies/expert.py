"""The centralised expert: maximum matching of defenders to intruders (paper section 3.4, eq. 5).

The expert wants, lexicographically, the most strongly assigned pairs (``p* < 0``) and then
the smallest value of the game ``V = sum p*`` over them. Both goals fold into one linear
assignment with cost ``p - M`` on negative pairs and ``0`` elsewhere, where ``M`` exceeds any
possible difference in ``V``: every extra negative pair is then worth more than any payoff sum.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.perception import Observation
from perimeter_defense.sim.solver import solve_pairs


def expert_assignment(
    payoffs: np.ndarray,
    mask: np.ndarray | None = None,
    incumbent: np.ndarray | None = None,
    keep_bonus: float = 0.0,
) -> np.ndarray:
    """Target intruder of each defender under the expert's maximum matching.

    Args:
        payoffs: payoff ``p*`` of each pair; ``+inf`` or NaN marks a pair that is not allowed.
        mask: optional boolean array, ``True`` where a pair is allowed.
        incumbent: ``(n,)`` each defender's current target (``-1``: none). With ``keep_bonus``
            its pair counts ``keep_bonus`` lower in the sum of payoffs: among matchings with
            the most pairs, the expert keeps a defender's target unless another matching is
            better by more than that (the count of pairs comes first as always).
        keep_bonus: non-negative, in the payoffs' units.

    Shapes:
        payoffs: ``(n, m)``; mask: ``(n, m)``; returns ``(n,)`` int, the intruder index of each
        defender's strongly assigned pair, ``-1`` for defenders left without one.
    """
    payoffs = np.asarray(payoffs, dtype=float)
    if payoffs.ndim != 2:
        raise PerimeterDefenseError(f"payoffs must have shape (n, m); got {payoffs.shape}")
    allowed = np.isfinite(payoffs) & (payoffs < 0)
    if incumbent is not None and keep_bonus > 0:
        rows = np.flatnonzero(np.asarray(incumbent) >= 0)
        cols = np.asarray(incumbent)[rows]
        keep = allowed[rows, cols]
        payoffs = payoffs.copy()
        payoffs[rows[keep], cols[keep]] -= keep_bonus
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != payoffs.shape:
            raise PerimeterDefenseError(
                f"mask shape {mask.shape} does not match payoffs shape {payoffs.shape}"
            )
        allowed &= mask
    targets = np.full(payoffs.shape[0], -1, dtype=np.int64)
    if mask is not None:
        # a mask (each defender's own candidates) leaves a sparse graph: its connected
        # components are independent assignments, each far smaller than the whole
        for rows, cols in _components(allowed):
            _assign(payoffs, allowed, rows, cols, targets)
        return targets
    _assign(
        payoffs,
        allowed,
        np.flatnonzero(allowed.any(axis=1)),
        np.flatnonzero(allowed.any(axis=0)),
        targets,
    )
    return targets


def _components(allowed: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(rows, columns) of each connected component of the bipartite graph of ``allowed``
    that holds at least one pair."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, m = allowed.shape
    r, c = np.nonzero(allowed)
    if r.size == 0:
        return []
    graph = coo_matrix((np.ones(r.size), (r, n + c)), shape=(n + m, n + m))
    _, label = connected_components(graph, directed=False)
    row_label, col_label = label[:n], label[n:]
    used = np.unique(row_label[r])
    order_r = np.argsort(row_label, kind="stable")
    order_c = np.argsort(col_label, kind="stable")
    bounds_r = (
        np.searchsorted(row_label[order_r], used, side="left"),
        np.searchsorted(row_label[order_r], used, side="right"),
    )
    bounds_c = (
        np.searchsorted(col_label[order_c], used, side="left"),
        np.searchsorted(col_label[order_c], used, side="right"),
    )
    return [
        (order_r[bounds_r[0][k] : bounds_r[1][k]], order_c[bounds_c[0][k] : bounds_c[1][k]])
        for k in range(used.size)
    ]


def _assign(
    payoffs: np.ndarray,
    allowed: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    targets: np.ndarray,
) -> None:
    """Write into ``targets`` the maximum matching of the sub-problem ``rows x cols``."""
    if rows.size == 0:
        return
    # only defenders and intruders with at least one negative pair can take part
    sub_allowed = allowed[np.ix_(rows, cols)]
    sub = np.where(sub_allowed, payoffs[np.ix_(rows, cols)], 0.0)
    big = 1.0 + 2.0 * min(sub.shape) * float(np.abs(sub).max())
    cost = np.where(sub_allowed, sub - big, 0.0)
    r, c = linear_sum_assignment(cost)
    keep = sub_allowed[r, c]
    targets[rows[r[keep]]] = cols[c[keep]]


def brute_force_assignment(payoffs: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """The obvious expert: enumerate every matching. A test reference; exponential in ``n``."""
    payoffs = np.asarray(payoffs, dtype=float)
    n, m = payoffs.shape
    allowed = np.isfinite(payoffs) & (payoffs < 0)
    if mask is not None:
        allowed &= np.asarray(mask, dtype=bool)
    best_score = (0, 0.0)
    best_targets = np.full(n, -1, dtype=np.int64)
    current = np.full(n, -1, dtype=np.int64)
    used = np.zeros(m, dtype=bool)

    def search(i: int, count: int, value: float) -> None:
        nonlocal best_score, best_targets
        if i == n:
            if count > best_score[0] or (count == best_score[0] and value < best_score[1] - 1e-12):
                best_score, best_targets = (count, value), current.copy()
            return
        current[i] = -1
        search(i + 1, count, value)
        for j in range(m):
            if allowed[i, j] and not used[j]:
                used[j], current[i] = True, j
                search(i + 1, count + 1, value + payoffs[i, j])
                used[j], current[i] = False, -1

    search(0, 0, 0.0)
    return best_targets


def matching_score(payoffs: np.ndarray, targets: np.ndarray) -> tuple[int, float]:
    """``(strongly assigned pairs, value of the game V)`` of an assignment (paper eq. 5)."""
    chosen = targets >= 0
    values = payoffs[np.flatnonzero(chosen), targets[chosen]]
    negative = values[values < 0]
    return int(negative.size), float(negative.sum())


class ExpertPolicy(Policy):
    """Centralised maximum matching with full information (paper eq. 5)."""

    name = "expert"
    centralised = True

    def act(self, game: Game) -> np.ndarray:
        # only pairs that can be negative matter to the matching (paper eq. 5)
        p = game.negative_payoffs()
        targets = np.full(p.shape[:2], -1, dtype=np.int64)
        for k in range(game.batch):  # one linear assignment per game
            targets[k] = expert_assignment(p[k])
        return targets


def window_mask(game: Game, metres: float) -> np.ndarray:
    """``(B, N, M)`` pairs whose intruder lies within ``metres`` of arc along the perimeter
    from the defender's azimuth (``R |wrap(psi_A - psi_D)| <= metres``), alive or not."""
    psi_d = game.defenders[..., 0]
    psi_a = np.arctan2(game.intruders[..., 1], game.intruders[..., 0])
    arc = game.radius * np.abs(wrap_angle(psi_a[:, None, :] - psi_d[:, :, None]))
    return arc <= metres


def window_assignment(game: Game, metres: float) -> np.ndarray:
    """``(B, N)`` the expert's matching (paper eq. 5) when each defender may only take an
    intruder within ``metres`` of its azimuth along the perimeter (:func:`window_mask`)."""
    p = game.negative_payoffs()
    allowed = window_mask(game, metres)
    targets = np.full(p.shape[:2], -1, dtype=np.int64)
    for k in range(game.batch):  # the window cuts the graph: one assignment per component
        targets[k] = expert_assignment(p[k], allowed[k])
    return targets


class WindowedExpertPolicy(Policy):
    """``expert-window``: the expert's matching with each defender restricted to intruders
    within ``window`` metres of its azimuth along the perimeter (centralised). At the default
    density a window of a metre or two loses almost nothing against the whole matching (see
    the results), while every target it gives lies near the defender: labels that a defender's
    own view can predict far better than the whole matching's.

    Args:
        window: arc along the perimeter, metres (default 2).
    """

    name = "expert-window"
    centralised = True

    def __init__(self, window: float = 2.0) -> None:
        if not isinstance(window, int | float) or isinstance(window, bool) or not window > 0:
            raise PerimeterDefenseError(
                f"window must be a positive number of metres; got {window!r}"
            )
        self.window = float(window)

    def act(self, game: Game) -> np.ndarray:
        return window_assignment(game, self.window)


def heading_geometry(
    game: Game, obs: Observation, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Where pursuing its target ``targets`` leads each defender, against its candidates.

    Returns ``(gap, arc)``: ``(B, N, F)`` how far (metres, along the perimeter) each
    candidate's breaching point, against the defender, lies from the target's (0 for the
    target itself; ``inf`` for empty slots and defenders without a target or candidates), and
    ``(B, N)`` the signed arc from the defender's azimuth to the target's breaching point
    (metres; NaN where ``gap`` is ``inf``)."""
    out = np.full(obs.candidates.shape, np.inf)
    arc = np.full(targets.shape, np.nan)
    b, i = np.nonzero((targets >= 0) & obs.candidate_mask.any(-1) & game.defender_alive)
    if b.size == 0:
        return out, arc
    r, nu = game.radius, game.config.speed_ratio
    me = game.defenders[b, i]
    aim, _ = solve_pairs(me, game.intruders[b, targets[b, i]], r, nu, validate=False)
    slots = np.maximum(obs.candidates[b, i], 0)
    theirs, _ = solve_pairs(
        me[:, None, :], game.intruders[b[:, None], slots], r, nu, validate=False
    )
    gap = r * np.abs(wrap_angle(theirs - aim[:, None]))
    out[b, i] = np.where(obs.candidate_mask[b, i], gap, np.inf)
    arc[b, i] = r * wrap_angle(aim - me[:, 0])
    return out, arc


def nearest_heading_slots(game: Game, obs: Observation, targets: np.ndarray) -> np.ndarray:
    """``(B, N)`` the candidate slot of each defender whose breaching point, against that
    defender, lies nearest (in azimuth) the breaching point of its target ``targets``:
    among its own candidates, the pursuit that moves it the way pursuing the target would.
    ``-1`` where the defender has no target or no candidate."""
    gap, _ = heading_geometry(game, obs, targets)
    return np.where(np.isfinite(gap).any(-1), np.argmin(gap, axis=-1), -1).astype(np.int64)


class HeadingExpertPolicy(Policy):
    """``expert-heading``: the expert's matching (full information), each defender restricted
    to its own candidates: it pursues its target when that is a candidate, else the candidate
    whose breaching point lies nearest its target's. What ``gnn`` learns to do, played by the
    centralised expert: the best a policy that only ever pursues its candidates is shown to
    reach here."""

    name = "expert-heading"
    centralised = True

    def act(self, game: Game) -> np.ndarray:
        obs = game.observation()
        targets = ExpertPolicy().act(game)
        hit = (
            obs.candidate_mask & (obs.candidates == targets[..., None]) & (targets[..., None] >= 0)
        )
        slot = np.where(hit.any(-1), np.argmax(hit, -1), nearest_heading_slots(game, obs, targets))
        chosen = np.take_along_axis(obs.candidates, np.maximum(slot, 0)[..., None], -1)[..., 0]
        return np.where((slot >= 0) & game.defender_alive, chosen, -1).astype(np.int64)
