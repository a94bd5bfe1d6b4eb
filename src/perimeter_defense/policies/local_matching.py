"""``local-matching`` and ``component-matching``: the expert's rule on local information; and
``greedy-matching``, the same local problem solved greedily.

A hand-written decentralised **reference**, not a learned policy: each defender solves the
expert's maximum matching (paper eq. 5: the most pairs with ``p* < 0``, then the smallest sum
of their payoffs) over what it may know, and pursues its own pair. It shows what local
information allows a defender that reasons exactly, so a learned policy's gap to the expert
splits into what the information loses (expert against this reference) and what the network
loses (this reference against the network).

Two implementations are kept side by side and tested equal on random small games:
:func:`local_matching_reference`, one :func:`~perimeter_defense.policies.expert.expert_assignment`
per defender on the dense payoff matrix (obviously correct, slow), and :func:`local_matching`,
the fast path that plays whole games at N = 1000: only the pairs some defender may use are
solved, and one compiled loop solves each defender's matching on the connected component of
its negative pairs that holds it (the matching of a graph is the union of its components'
matchings, so the other components cannot change the defender's pair).

``greedy-matching`` is a reading of the paper's ``greedy`` (paper section 5.3.1: "greedily
chooses an assignment that minimizes the payoff", "at small scales, only a few combinations
are available in matching defender-intruder pairs and thus the greedy algorithm would perform
similarly to the expert"): each defender assigns the pairs of its K-hop problem lowest payoff
first, every defender and intruder once (:func:`greedy_assignment`), and pursues its own pair.
It runs on the slow path only (one dense problem per defender), for the paper's team sizes.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.expert import expert_assignment
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.payoffs import radial_payoff_bound
from perimeter_defense.sim.perception import Observation, candidate_matrix
from perimeter_defense.sim.solver import solve_pairs

#: What a defender hears: ``khop`` (itself and its ``K``-hop neighbours) or ``component``
#: (its whole connected component of the communication graph, unlimited hops).
SCOPES = ("khop", "component")
#: Which intruders a heard defender contributes: ``candidates`` (its ``N_A^f`` nearest sensed
#: ones, the pooled perception of greedy and random and the networks' inputs) or ``sensed``
#: (every one in its field of view and range).
SENSING = ("candidates", "sensed")
#: How a defender solves its local problem: the expert's maximum matching (paper eq. 5) or a
#: greedy assignment, lowest payoff first.
SOLVERS = ("matching", "greedy")


def greedy_assignment(payoffs: np.ndarray) -> np.ndarray:
    """``(N,)`` intruder of each defender (``-1``: none) when the pairs of ``payoffs``
    ``(N, M)`` are taken lowest payoff first, each defender and intruder once, over the
    finite pairs (ties: the lower defender, then the lower intruder)."""
    payoffs = np.asarray(payoffs, dtype=np.float64)
    order = np.argsort(payoffs, axis=None, kind="stable")
    return _greedy_walk(np.ascontiguousarray(payoffs), order)


@numba.njit(cache=True)
def _greedy_walk(payoffs, order):  # pragma: no cover - compiled
    # the sorted pairs in turn, until every defender or every intruder is taken
    n, m = payoffs.shape
    out = np.full(n, -1, dtype=np.int64)
    free_d = np.ones(n, dtype=np.bool_)
    free_a = np.ones(m, dtype=np.bool_)
    left = min(n, m)
    for flat in order:
        i, j = flat // m, flat % m
        if left == 0 or not np.isfinite(payoffs[i, j]):
            break
        if free_d[i] and free_a[j]:
            out[i] = j
            free_d[i] = False
            free_a[j] = False
            left -= 1
    return out


class LocalMatchingPolicy(Policy):
    """The expert's maximum matching (paper eq. 5), solved by each defender on what it may know.

    Defender ``i`` uses exactly:

    - the defenders it hears, ``H_i``: itself and every alive defender within ``K`` hops of the
      communication graph (``K = game.perception_config.hops``; ``scope="component"``: its whole
      connected component, unlimited hops);
    - the intruders ``J_i``: the candidates (the ``N_A^f`` nearest sensed intruders, rules
      section 5) of the defenders of ``H_i``, the K-hop pooled perception of ``greedy`` and
      ``random`` (``intruders="sensed"``: every intruder in the field of view and range of a
      defender of ``H_i``);
    - the payoff ``p*`` of every pair of ``H_i x J_i`` (for pairs whose radial bound shows
      ``p* >= 0`` only that bound: such a pair cannot be strongly assigned).

    Nothing else: not the positions of the defenders it does not hear, nor their intentions.
    It solves the maximum matching of ``H_i x J_i`` and pursues its own pair, or holds when it
    has none (as the expert's unmatched defenders do). Two defenders that solve different
    problems may pick the same intruder (``+negotiate`` settles that as for every local
    policy). Under ``scope="component"`` every defender of a component solves the same
    problem, so one matching per component gives every member's pair, one-to-one within the
    component; ``H_i`` then holds every defender the expert's matching could need, and where
    ``J_i`` holds every intruder too it is the expert's.

    Args:
        scope: ``"khop"`` (``local-matching``) or ``"component"`` (``component-matching``).
        intruders: ``"candidates"`` or ``"sensed"`` (names ending in ``-sensed``).
    """

    def __init__(
        self, scope: str = "khop", intruders: str = "candidates", solver: str = "matching"
    ) -> None:
        if solver not in SOLVERS:
            raise PerimeterDefenseError(
                f"solver must be one of {', '.join(SOLVERS)}; got {solver!r}"
            )
        if scope not in SCOPES:
            raise PerimeterDefenseError(f"scope must be one of {', '.join(SCOPES)}; got {scope!r}")
        if intruders not in SENSING:
            raise PerimeterDefenseError(
                f"intruders must be one of {', '.join(SENSING)}; got {intruders!r}"
            )
        self.scope = scope
        self.intruders = intruders
        self.solver = solver
        self.name = "local-matching" if scope == "khop" else "component-matching"
        if solver == "greedy":
            self.name = "greedy-matching" if scope == "khop" else "component-greedy"
        if intruders != "candidates":
            self.name += f"-{intruders}"

    def act(self, game: Game) -> np.ndarray:
        hops = game.perception_config.hops if self.scope == "khop" else None
        if self.solver == "greedy":
            return local_greedy(game, hops, self.intruders)
        return local_matching(game, hops, self.intruders)


class ComponentMatchingPolicy(LocalMatchingPolicy):
    """``component-matching``: :class:`LocalMatchingPolicy` with ``scope="component"``, each
    defender hearing its whole connected component of the communication graph."""

    def __init__(self, intruders: str = "candidates") -> None:
        super().__init__(scope="component", intruders=intruders)


# ----------------------------------------------------------------------------------------
# the obvious reference


def heard_defenders(adjacency: np.ndarray, i: int, hops: int | None) -> np.ndarray:
    """Sorted defenders within ``hops`` hops of ``i`` on a dense ``(N, N)`` adjacency, ``i``
    included (``hops=None``: its whole connected component). Breadth-first, one hop a round."""
    heard = {i}
    frontier = {i}
    rounds = 0
    while frontier and (hops is None or rounds < hops):
        frontier = {int(j) for k in frontier for j in np.flatnonzero(adjacency[k])} - heard
        heard |= frontier
        rounds += 1
    return np.array(sorted(heard), dtype=np.int64)


def local_matching_reference(
    game: Game,
    hops: int | None,
    intruders: str = "candidates",
    solve: Callable[[np.ndarray], np.ndarray] = expert_assignment,
) -> np.ndarray:
    """``(B, N)`` each defender's pair in the expert's matching of its own local problem.

    The slow and obvious statement of :class:`LocalMatchingPolicy` (a test reference): for
    every alive defender, its heard defenders by breadth-first search, their candidates (or
    sensed intruders), the
    dense payoff matrix of every alive pair (``game.payoffs()``) cut to those rows and
    columns, one :func:`~perimeter_defense.policies.expert.expert_assignment` (or ``solve``:
    :func:`greedy_assignment` for ``greedy-matching``).
    """
    obs = game.observation()
    payoffs = game.payoffs()
    b, n = game.defender_alive.shape
    out = np.full((b, n), -1, dtype=np.int64)
    for g in range(b):
        adjacency = obs.adjacency[g]
        for i in np.flatnonzero(game.defender_alive[g]):
            heard = heard_defenders(adjacency, int(i), hops)
            if intruders == "sensed":
                sensed = np.flatnonzero(obs.sensed[g, heard].any(axis=0))
            else:
                sensed = np.unique(obs.candidates[g, heard][obs.candidate_mask[g, heard]])
            if sensed.size == 0:
                continue
            pick = solve(payoffs[g][np.ix_(heard, sensed)])[heard == i][0]
            if pick >= 0:
                out[g, i] = sensed[pick]
    return out


# ----------------------------------------------------------------------------------------
# the fast path


def local_matching(game: Game, hops: int | None, intruders: str = "candidates") -> np.ndarray:
    """``(B, N)`` target of each defender under :class:`LocalMatchingPolicy` (``hops=None``:
    the component scope); equal to :func:`local_matching_reference`.

    Every game of the batch is one block of a block-diagonal problem (row ``g N + i``,
    column ``g M + j``), so one compiled loop serves the whole batch.
    """
    b, n = game.defender_alive.shape
    m = game.intruders.shape[1]
    out = np.full((b, n), -1, dtype=np.int64)
    problem = _local_problem(game, hops, intruders)
    if problem is None:
        return out
    heard, cand = problem
    negative = local_negative_pairs(game, heard, cand, transitive=hops is None)
    flat = np.full(b * n, -1, dtype=np.int64)
    _solve_local(
        heard.indptr.astype(np.int64),
        heard.indices.astype(np.int64),
        cand.indptr.astype(np.int64),
        cand.indices.astype(np.int64),
        negative.indptr.astype(np.int64),
        negative.indices.astype(np.int64),
        negative.data.astype(float),
        game.defender_alive.ravel(),
        hops is None,
        b * m,
        flat,
    )
    # column g M + j -> intruder j of game g
    return np.where(flat >= 0, flat % m, -1).reshape(b, n)


def _local_problem(
    game: Game, hops: int | None, intruders: str
) -> tuple[sparse.csr_array, sparse.csr_array] | None:
    """What every defender hears and senses (:func:`heard_matrix`, :func:`sensed_matrix`),
    or None when there is nothing to decide."""
    n, m = game.defender_alive.shape[1], game.intruders.shape[1]
    if n == 0 or m == 0 or not game.intruder_alive.any():
        return None
    obs = game.observation()
    return heard_matrix(obs, hops), sensed_matrix(obs, m, intruders)


def local_greedy(game: Game, hops: int | None, intruders: str = "candidates") -> np.ndarray:
    """``(B, N)`` target of each defender under ``greedy-matching``: its pair in the greedy
    assignment of its own local problem; equal to :func:`local_matching_reference` with
    ``solve=greedy_assignment``, with the heard sets and pooled intruders read from sparse
    rows instead of one breadth-first search per defender."""
    b, n = game.defender_alive.shape
    m = game.intruders.shape[1]
    out = np.full((b, n), -1, dtype=np.int64)
    problem = _local_problem(game, hops, intruders)
    if problem is None:
        return out
    heard, cand = problem
    pooled = (heard @ cand).tocsr()
    pooled.sort_indices()
    payoffs = game.payoffs()
    for row in np.flatnonzero(game.defender_alive.ravel()):
        g = row // n
        rows = heard.indices[heard.indptr[row] : heard.indptr[row + 1]] - g * n
        cols = pooled.indices[pooled.indptr[row] : pooled.indptr[row + 1]] - g * m
        if cols.size == 0:
            continue
        pick = greedy_assignment(payoffs[g][np.ix_(rows, cols)])[rows == row - g * n][0]
        if pick >= 0:
            out[g, row - g * n] = cols[pick]
    return out


def heard_matrix(obs: Observation, hops: int | None) -> sparse.csr_array:
    """``(B N, B N)`` 0/1 CSR, row ``i``: the defenders ``i`` hears (itself included), within
    ``hops`` hops of the communication graph or, for ``None``, its connected component."""
    graph = obs.graph
    size = graph.shape[0]
    if hops is not None:
        step = (graph + sparse.eye_array(size, format="csr")).tocsr()
        step.data[:] = 1.0
        heard = sparse.eye_array(size, format="csr")
        for _ in range(hops):
            heard = (step @ heard).tocsr()
            heard.data[:] = 1.0
        heard.sort_indices()
        return heard
    _, label = connected_components(graph, directed=False)
    order = np.argsort(label, kind="stable")
    counts = np.bincount(label)
    start = np.r_[0, np.cumsum(counts)[:-1]]
    length = counts[label]
    indptr = np.r_[0, np.cumsum(length)]
    within = np.arange(indptr[-1]) - np.repeat(indptr[:-1], length)
    indices = order[np.repeat(start[label], length) + within]
    return sparse.csr_array((np.ones(indices.size), indices, indptr), shape=(size, size))


def sensed_matrix(obs: Observation, m: int, intruders: str) -> sparse.csr_array:
    """What each defender senses itself, a ``(B N, B M)`` 0/1 CSR (row ``g N + i``, column
    ``g M + j``): every intruder in its field of view and range (``"sensed"``) or only its
    ``N_A^f`` candidates (``"candidates"``)."""
    b, n, _ = obs.candidates.shape
    if intruders == "sensed":
        g, i, j = np.nonzero(obs.sensed)
        rows, cols = g * n + i, g * m + j
    else:
        local = candidate_matrix(obs, m).tocoo()
        rows, cols = local.row, local.col + (local.row // n) * m
    out = sparse.csr_array((np.ones(rows.size), (rows, cols)), shape=(b * n, b * m))
    out.sum_duplicates()
    out.data[:] = 1.0
    out.sort_indices()
    return out


def local_negative_pairs(
    game: Game, heard: sparse.csr_array, cand: sparse.csr_array, transitive: bool = False
) -> sparse.csr_array:
    """``(B N, B M)`` CSR of the payoff of every pair some defender may use that is negative.

    A defender ``d`` and an intruder ``j`` meet in defender ``i``'s problem iff ``d`` is heard
    by ``i`` and ``j`` is a candidate of a defender ``i`` hears: the pairs of
    ``heard @ heard @ cand`` (``heard`` is symmetric; ``transitive``, the component scope:
    ``heard @ cand``). Only those are solved, and only where the radial lower bound on ``p*``
    is negative (as ``game.negative_payoffs()``).
    """
    b, n = game.defender_alive.shape
    m = game.intruders.shape[1]
    pooled = heard @ cand
    reach = (pooled if transitive else heard @ pooled).tocoo()
    rows = reach.row.astype(np.int64)
    cols = reach.col.astype(np.int64)
    g, d, j = rows // n, rows % n, cols % m
    keep = game.defender_alive[g, d] & game.intruder_alive[g, j]
    rows, cols, g, d, j = rows[keep], cols[keep], g[keep], d[keep], j[keep]
    me, them = game.defenders[g, d], game.intruders[g, j]
    r, nu = game.radius, game.config.speed_ratio
    bound = radial_payoff_bound(me, them, r, nu)
    open_ = bound < 0
    payoff = np.full(rows.size, np.inf)
    if open_.any():
        payoff[open_] = solve_pairs(me[open_], them[open_], r, nu, validate=False)[1]
    win = payoff < 0
    out = sparse.csr_array((payoff[win], (rows[win], cols[win])), shape=(b * n, b * m))
    out.sort_indices()
    return out


@numba.njit(cache=True)
def _assign_rows(cost: np.ndarray) -> np.ndarray:
    """Minimum-cost assignment of every row of ``cost`` (rows <= columns) to its own column:
    the shortest augmenting path algorithm of Crouse (2016), as scipy's
    ``linear_sum_assignment``. Returns the column of each row."""
    nr, nc = cost.shape
    u = np.zeros(nr)
    v = np.zeros(nc)
    col4row = np.full(nr, -1, dtype=np.int64)
    row4col = np.full(nc, -1, dtype=np.int64)
    path = np.full(nc, -1, dtype=np.int64)
    shortest = np.empty(nc)
    remaining = np.empty(nc, dtype=np.int64)
    in_rows = np.zeros(nr, dtype=np.bool_)
    in_cols = np.zeros(nc, dtype=np.bool_)
    for current in range(nr):
        for k in range(nc):
            remaining[k] = nc - k - 1
        left = nc
        in_rows[:] = False
        in_cols[:] = False
        shortest[:] = np.inf
        low = 0.0
        sink = -1
        i = current
        while sink == -1:
            in_rows[i] = True
            index = -1
            lowest = np.inf
            for k in range(left):
                j = remaining[k]
                reduced = low + cost[i, j] - u[i] - v[j]
                if reduced < shortest[j]:
                    path[j] = i
                    shortest[j] = reduced
                if shortest[j] < lowest or (shortest[j] == lowest and row4col[j] == -1):
                    lowest = shortest[j]
                    index = k
            low = lowest
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            in_cols[j] = True
            left -= 1
            remaining[index] = remaining[left]
        u[current] += low
        for i in range(nr):
            if in_rows[i] and i != current:
                u[i] += low - shortest[col4row[i]]
        for j in range(nc):
            if in_cols[j]:
                v[j] -= low - shortest[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            nxt = col4row[i]
            col4row[i] = j
            j = nxt
            if i == current:
                break
    return col4row


def assign_rows(cost: np.ndarray) -> np.ndarray:
    """The compiled assignment on any rectangle: ``(n, m)`` cost -> the column of each row,
    ``-1`` for rows left over when ``n > m`` (the minimum total cost, as scipy's)."""
    cost = np.ascontiguousarray(cost, dtype=float)
    n, m = cost.shape
    if n <= m:
        return _assign_rows(cost)
    out = np.full(n, -1, dtype=np.int64)
    row_of_col = _assign_rows(np.ascontiguousarray(cost.T))
    out[row_of_col] = np.arange(m)
    return out


@numba.njit(cache=True)
def _component(allowed: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the connected component of row ``start`` in the bipartite graph
    of ``allowed``, breadth-first."""
    nr, nc = allowed.shape
    seen_r = np.zeros(nr, dtype=np.bool_)
    seen_c = np.zeros(nc, dtype=np.bool_)
    queue_r = np.empty(nr, dtype=np.int64)
    queue_c = np.empty(nc, dtype=np.int64)
    queue_r[0] = start
    seen_r[start] = True
    kr, kc, qr, qc = 1, 0, 0, 0
    while qr < kr or qc < kc:
        while qr < kr:
            a = queue_r[qr]
            qr += 1
            for c in range(nc):
                if allowed[a, c] and not seen_c[c]:
                    seen_c[c] = True
                    queue_c[kc] = c
                    kc += 1
        while qc < kc:
            c = queue_c[qc]
            qc += 1
            for a in range(nr):
                if allowed[a, c] and not seen_r[a]:
                    seen_r[a] = True
                    queue_r[kr] = a
                    kr += 1
    return queue_r[:kr], queue_c[:kc]


@numba.njit(cache=True)
def _expert_columns(payoff: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """The expert's matching of one sub-problem (``expert._assign``: cost ``p - big`` on
    negative pairs, 0 elsewhere): the column of each row, ``-1`` for none."""
    nr, nc = payoff.shape
    largest = 0.0
    for a in range(nr):
        for c in range(nc):
            if allowed[a, c]:
                largest = max(largest, abs(payoff[a, c]))
    big = 1.0 + 2.0 * min(nr, nc) * largest
    cost = np.where(allowed, payoff - big, 0.0)
    col = np.full(nr, -1, dtype=np.int64)
    if nr <= nc:
        col = _assign_rows(cost)
    else:
        row_of_col = _assign_rows(np.ascontiguousarray(cost.T))
        for c in range(nc):
            col[row_of_col[c]] = c
    for a in range(nr):
        if col[a] >= 0 and not allowed[a, col[a]]:
            col[a] = -1
    return col


@numba.njit(cache=True)
def _solve_local(h_ptr, h_idx, c_ptr, c_idx, n_ptr, n_idx, n_val, alive, share, cols, out):
    # For each alive defender i: its problem H_i x J_i as a dense matrix of negative pairs,
    # the component of i in it, the expert's matching of that component, i's pair. With
    # ``share`` (the component scope) every defender of that component has the same problem,
    # so all of them take their pair from this one solve.
    rows = h_ptr.shape[0] - 1
    in_j = np.full(cols, -1, dtype=np.int64)
    local_j = np.empty(cols, dtype=np.int64)
    col_of = np.empty(cols, dtype=np.int64)
    done = np.zeros(rows, dtype=np.bool_)
    for i in range(rows):
        if not alive[i] or done[i] or n_ptr[i] == n_ptr[i + 1]:
            continue
        lo, hi = h_ptr[i], h_ptr[i + 1]
        nj = 0
        for t in range(lo, hi):
            d = h_idx[t]
            for s in range(c_ptr[d], c_ptr[d + 1]):
                j = c_idx[s]
                if in_j[j] != i:
                    in_j[j] = i
                    local_j[j] = nj
                    col_of[nj] = j
                    nj += 1
        payoff = np.zeros((hi - lo, nj))
        allowed = np.zeros((hi - lo, nj), dtype=np.bool_)
        me = -1
        for a in range(hi - lo):
            d = h_idx[lo + a]
            if d == i:
                me = a
            for t in range(n_ptr[d], n_ptr[d + 1]):
                j = n_idx[t]
                if in_j[j] == i:
                    payoff[a, local_j[j]] = n_val[t]
                    allowed[a, local_j[j]] = True
        comp_r, comp_c = _component(allowed, me)
        if comp_c.shape[0] == 0:
            continue
        sub_p = np.empty((comp_r.shape[0], comp_c.shape[0]))
        sub_a = np.empty((comp_r.shape[0], comp_c.shape[0]), dtype=np.bool_)
        for a in range(comp_r.shape[0]):
            for c in range(comp_c.shape[0]):
                sub_p[a, c] = payoff[comp_r[a], comp_c[c]]
                sub_a[a, c] = allowed[comp_r[a], comp_c[c]]
        col = _expert_columns(sub_p, sub_a)
        for a in range(comp_r.shape[0]):
            if not share and comp_r[a] != me:
                continue
            d = h_idx[lo + comp_r[a]]
            if col[a] >= 0:
                out[d] = col_of[comp_c[col[a]]]
            done[d] = True
