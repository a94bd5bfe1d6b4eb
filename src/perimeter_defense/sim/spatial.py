"""Searches that cost only neighbours: the fast path of perception and of the game's threats.

The dense reference (:mod:`perimeter_defense.sim.perception`, :func:`~perimeter_defense.sim.
payoffs.lazy_argmin`) compares every defender with every intruder, ``O(N M)`` per step. Here
KD-trees (``scipy.spatial.cKDTree``) over the agents of each game propose a *superset* of the
answer, with a relative margin; the answer is then computed on that superset with the
reference's own formulas and tie-breaking (lowest index). So every search returns exactly what
the dense reference returns, at a cost proportional to the neighbours it visits:

- :func:`nearest_sensed`: the ``N_A^f`` nearest sensed intruders of each defender (3-D
  distance is monotone in the ground distance from the defender's ground projection, so a 2-D
  tree over intruders answers it; the query widens until ``N_A^f`` sensed ones are certain);
- :func:`neighbour_graph`: the communication graph, from the pairs within ``r_c``
  (:func:`neighbour_lists` without the sparse matrices);
- :func:`threat_argmin`: each intruder's most threatening defender (lowest payoff ``p*``).
  For any base point ``B`` on the intruder's visible arc, ``p*(d) >= R gc(d, B) / v_D -
  |a - B| / v_A`` (the intruder may pick ``B``), with ``gc`` the great-circle angle. With a
  few such points along the arc, a box of defenders whose bound exceeds the best payoff found
  so far cannot hold the answer: a branch-and-bound descent of a KD-tree over the defenders
  (compiled, :func:`_build_tree`) solves only a handful of pairs per intruder.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from perimeter_defense.sim.geometry import dome_to_cartesian
from perimeter_defense.sim.payoffs import _pair_payoff

#: Relative margin by which a tree query over-reaches, so that rounding never drops an answer.
MARGIN = 1e-7


def _ground_frame(defenders: np.ndarray, radius: float):
    psi, phi = defenders[..., 0], defenders[..., 1]
    normal = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    ground = radius * np.cos(phi)[..., None] * normal
    return normal, ground, radius * np.sin(phi)


def nearest_sensed(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    field_of_view: float,
    sensing_range: float,
    k: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest sensed intruders of each defender, nearest first (ties: lower index).

    Equal to ``argsort(where(sensed, distance, inf), stable)[..., :k]`` of the dense
    reference, with its validity mask; invalid slots hold ``0``.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)`` -> two ``(B, N, k)`` arrays.
    """
    b, n = defenders.shape[:2]
    nearest = np.zeros((b, n, k), dtype=np.int64)
    valid = np.zeros((b, n, k), dtype=bool)
    half_fov = field_of_view / 2
    for g in range(b):
        di = np.flatnonzero(defender_alive[g])
        ai = np.flatnonzero(intruder_alive[g])
        if di.size == 0 or ai.size == 0 or k == 0:
            continue
        points = intruders[g, ai]
        normal, ground, height = _ground_frame(defenders[g, di], radius)
        if di.size * ai.size <= SCAN_PAIRS_MAX:
            # a compiled scan of every pair beats the tree's overhead on small teams
            index = np.full((di.size, k), -1, dtype=np.int64)
            _nearest_scan(
                normal,
                ground,
                height,
                np.ascontiguousarray(points),
                ai,
                k,
                float(np.cos(half_fov)),
                bool(half_fov >= np.pi),
                float(sensing_range),
                index,
            )
            nearest[g, di] = np.maximum(index, 0)
            valid[g, di] = index >= 0
            continue
        tree = cKDTree(points)
        rows = np.arange(di.size)
        kq = min(ai.size, max(2 * k, 16))
        while rows.size:
            tdist, tidx = tree.query(ground[rows], k=kq)
            tdist, tidx = tdist.reshape(rows.size, kq), tidx.reshape(rows.size, kq)
            # the reference's formulas, term by term, on the proposed pairs
            offset = points[tidx] - ground[rows][:, None, :]
            nr = normal[rows]
            along = offset[..., 0] * nr[:, None, 0] + offset[..., 1] * nr[:, None, 1]
            gd = np.hypot(offset[..., 0], offset[..., 1])
            if half_fov >= np.pi:
                ok = np.ones_like(along, dtype=bool)
            else:
                ok = along >= gd * np.cos(half_fov) - 1e-12 * (1 + gd)
            ok &= gd <= sensing_range
            if kq >= k:
                kth = np.sort(np.where(ok, gd, np.inf), axis=1)[:, k - 1]
            else:
                kth = np.full(rows.size, np.inf)
            limit = np.minimum(kth, sensing_range)
            done = (kq >= ai.size) | (tdist[:, -1] > limit * (1 + MARGIN) + 1e-12)
            if done.any():
                r = rows[done]
                index = ai[tidx[done]]
                dist = np.sqrt(gd[done] ** 2 + height[r][:, None] ** 2)
                masked = np.where(ok[done], dist, np.inf)
                by_index = np.argsort(index, axis=1, kind="stable")
                index = np.take_along_axis(index, by_index, 1)
                masked = np.take_along_axis(masked, by_index, 1)
                order = np.argsort(masked, axis=1, kind="stable")[:, :k]
                kk = order.shape[1]
                nearest[g, di[r], :kk] = np.take_along_axis(index, order, 1)
                valid[g, di[r], :kk] = np.take_along_axis(masked, order, 1) < np.inf
            rows = rows[~done]
            kq = min(ai.size, 4 * kq)
    nearest[~valid] = 0
    return nearest, valid


#: Pairs per game up to which :func:`nearest_sensed` scans every pair instead of a tree.
SCAN_PAIRS_MAX = 300 * 300


@numba.njit(cache=True)
def _nearest_scan(normal, ground, height, points, ai, k, cos_half, full_view, srange, index):
    # the reference's formulas pair by pair; keeps the k nearest by insertion, ties to the
    # lower index (the scan runs in index order and inserts after equal distances)
    best = np.empty(k)
    for i in range(ground.shape[0]):
        count = 0
        for t in range(points.shape[0]):
            o0 = points[t, 0] - ground[i, 0]
            o1 = points[t, 1] - ground[i, 1]
            along = o0 * normal[i, 0] + o1 * normal[i, 1]
            gd = np.hypot(o0, o1)
            if not full_view and not (along >= gd * cos_half - 1e-12 * (1 + gd)):
                continue
            if not gd <= srange:
                continue
            d = np.sqrt(gd**2 + height[i] ** 2)
            if count == k and not d < best[k - 1]:
                continue
            at = count if count < k else k - 1
            while at > 0 and best[at - 1] > d:
                if at < k:
                    best[at] = best[at - 1]
                    index[i, at] = index[i, at - 1]
                at -= 1
            best[at] = d
            index[i, at] = ai[t]
            count = min(count + 1, k)


def neighbour_graph(
    defenders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    n_features: int,
    communication_range: float,
) -> tuple[np.ndarray, np.ndarray, sparse.csr_array, sparse.csr_array]:
    """Each alive defender's ``N_D^f`` nearest alive defenders within ``r_c``, and the graph.

    Returns neighbours ``(B, N, F_D)`` (nearest first, ties by index, ``-1`` padded), their
    mask, and the symmetrised adjacency ``A`` and shift ``D^-1/2 A D^-1/2`` as sparse
    block-diagonal ``(B N, B N)`` matrices (row ``g N + i`` is defender ``i`` of game ``g``),
    entry for entry equal to the dense reference.
    """
    neighbours, mask, edges = neighbour_lists(
        defenders, radius, defender_alive, n_features, communication_range
    )
    adjacency = graph_from_edges(*edges)
    return neighbours, mask, adjacency, normalised_shift(adjacency)


def neighbour_lists(
    defenders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    n_features: int,
    communication_range: float,
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, int]]:
    """:func:`neighbour_graph`'s neighbour lists and mask, with the graph left as its kept
    links ``(rows, cols, B N)`` (global indices; :func:`graph_from_edges` builds it): a
    policy that reads only the lists never pays for the sparse matrices."""
    b, n = defenders.shape[:2]
    k = min(n_features, max(n - 1, 0))
    neighbours = np.full((b, n, n_features), -1, dtype=np.int64)
    mask = np.zeros((b, n, n_features), dtype=bool)
    xyz = dome_to_cartesian(defenders, radius)
    rows, cols = [], []
    for g in range(b):
        di = np.flatnonzero(defender_alive[g])
        if di.size < 2 or k == 0:
            continue
        tree = cKDTree(xyz[g, di])
        pairs = tree.query_pairs(communication_range * (1 + MARGIN) + 1e-12, output_type="ndarray")
        if pairs.size == 0:
            continue
        src = np.concatenate([di[pairs[:, 0]], di[pairs[:, 1]]])
        dst = np.concatenate([di[pairs[:, 1]], di[pairs[:, 0]]])
        dist = np.linalg.norm(xyz[g, src] - xyz[g, dst], axis=-1)
        keep = dist <= communication_range
        src, dst, dist = src[keep], dst[keep], dist[keep]
        order = np.lexsort((dst, dist, src))
        src, dst = src[order], dst[order]
        start = np.flatnonzero(np.r_[True, src[1:] != src[:-1]])
        rank = np.arange(src.size) - np.repeat(start, np.diff(np.r_[start, src.size]))
        sel = rank < k
        neighbours[g, src[sel], rank[sel]] = dst[sel]
        mask[g, src[sel], rank[sel]] = True
        rows.append(g * n + src[sel])
        cols.append(g * n + dst[sel])
    r = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    return neighbours, mask, (r, c, b * n)


def graph_from_edges(rows: np.ndarray, cols: np.ndarray, size: int) -> sparse.csr_array:
    """The symmetrised 0/1 adjacency ``(size, size)`` CSR (sorted indices) of kept links."""
    adjacency = sparse.coo_array(
        (np.ones(2 * rows.size), (np.r_[rows, cols], np.r_[cols, rows])), shape=(size, size)
    ).tocsr()
    adjacency.sum_duplicates()
    adjacency.data[:] = 1.0
    adjacency.sort_indices()
    return adjacency


def normalised_shift(adjacency):
    """The graph shift operator ``D^-1/2 A D^-1/2`` of a symmetric 0/1 adjacency: dense
    ``(B, N, N)`` (each game's own) or a ``scipy.sparse`` CSR array with sorted indices.
    Its eigenvalues lie in ``[-1, 1]``, so ``S^k X`` stays bounded whatever the team size; a
    defender without neighbours gets a zero row."""
    if sparse.issparse(adjacency):
        degree = np.asarray(adjacency.sum(1)).ravel().astype(float)
        inv_sqrt = _inverse_sqrt(degree)
        shift = adjacency.copy().astype(float)
        row_of = np.repeat(np.arange(adjacency.shape[0]), np.diff(adjacency.indptr))
        shift.data = inv_sqrt[row_of] * shift.data * inv_sqrt[adjacency.indices]
        return shift
    inv_sqrt = _inverse_sqrt(adjacency.sum(-1))
    return inv_sqrt[..., :, None] * adjacency * inv_sqrt[..., None, :]


def _inverse_sqrt(degree: np.ndarray) -> np.ndarray:
    return np.where(degree > 0, 1.0 / np.sqrt(np.maximum(degree, 1e-12)), 0.0)


# ----------------------------------------------------------------------------------------
# most threatening defender: branch and bound over a KD-tree of the defenders

_LEAF = 8
#: Base points sampled along each intruder's visible arc for the lower bounds.
ARC_SAMPLES = 5


@numba.njit(cache=True)
def _build_tree(points):
    # balanced KD-tree: node k covers perm[start[k]:stop[k]], box lo[k]..hi[k]; children
    # left[k], right[k] (-1 for a leaf)
    n = points.shape[0]
    cap = 2 * (n // _LEAF + 1) + 1
    cap = max(cap * 2, 3)
    start = np.zeros(cap, np.int64)
    stop = np.zeros(cap, np.int64)
    left = np.full(cap, -1, np.int64)
    right = np.full(cap, -1, np.int64)
    lo = np.zeros((cap, 3))
    hi = np.zeros((cap, 3))
    perm = np.arange(n)
    stack = np.zeros(cap, np.int64)
    count = 1
    start[0], stop[0] = 0, n
    top = 1
    stack[0] = 0
    while top > 0:
        top -= 1
        k = stack[top]
        a, b = start[k], stop[k]
        for c in range(3):
            lo[k, c] = math.inf
            hi[k, c] = -math.inf
        for t in range(a, b):
            for c in range(3):
                v = points[perm[t], c]
                lo[k, c] = min(lo[k, c], v)
                hi[k, c] = max(hi[k, c], v)
        if b - a <= _LEAF:
            continue
        dim = 0
        for c in range(1, 3):
            if hi[k, c] - lo[k, c] > hi[k, dim] - lo[k, dim]:
                dim = c
        seg = perm[a:b].copy()
        order = np.argsort(points[seg, dim], kind="mergesort")
        perm[a:b] = seg[order]
        mid = (a + b) // 2
        left[k], right[k] = count, count + 1
        start[count], stop[count] = a, mid
        start[count + 1], stop[count + 1] = mid, b
        stack[top] = count
        stack[top + 1] = count + 1
        top += 2
        count += 2
    return perm, start, stop, left, right, lo, hi


@numba.njit(cache=True, inline="always")
def _box_gap2(lo, hi, k, x, y, z):
    # squared distance from (x, y, z) to box k
    s = 0.0
    for c in range(3):
        v = x if c == 0 else (y if c == 1 else z)
        if v < lo[k, c]:
            s += (lo[k, c] - v) ** 2
        elif v > hi[k, c]:
            s += (v - hi[k, c]) ** 2
    return s


@numba.njit(cache=True, inline="always")
def _bound(gap2, bx, by, tau, samples):
    # lower bound on p* / R over a box (or a point) at squared distances gap2(s) from B_s
    lb = -math.inf
    for s in range(samples):
        c = math.sqrt(gap2[s])
        gc = 2.0 * math.asin(min(0.5 * c, 1.0))
        lb = max(lb, gc - tau[s])
    return lb


@numba.njit(cache=True, inline="always")
def _push(keys, items, size, key, item):
    if size == keys.shape[0]:
        k2 = np.empty(2 * size)
        i2 = np.empty(2 * size, np.int64)
        k2[:size] = keys[:size]
        i2[:size] = items[:size]
        keys, items = k2, i2
    t = size
    keys[t] = key
    items[t] = item
    while t > 0:
        up = (t - 1) // 2
        if keys[up] <= keys[t]:
            break
        keys[up], keys[t] = keys[t], keys[up]
        items[up], items[t] = items[t], items[up]
        t = up
    return keys, items, size + 1


@numba.njit(cache=True, inline="always")
def _pop(keys, items, size):
    key, item = keys[0], items[0]
    size -= 1
    keys[0], items[0] = keys[size], items[size]
    t = 0
    while True:
        c = 2 * t + 1
        if c >= size:
            break
        if c + 1 < size and keys[c + 1] < keys[c]:
            c += 1
        if keys[t] <= keys[c]:
            break
        keys[c], keys[t] = keys[t], keys[c]
        items[c], items[t] = items[t], items[c]
        t = c
    return key, item, size


@numba.njit(cache=True)
def _threat_tree(
    defenders, intruders, g, alive_idx, unit, tree, rows, radius, nu, samples, index, value
):
    # best-first branch and bound: boxes and defenders in order of their lower bound; stop
    # once the smallest bound left exceeds the best exact payoff (with a margin, so that
    # every defender that could equal it is solved and ties go to the lowest index)
    perm, start, stop, left, right, lo, hi = tree
    bx = np.empty(samples)
    by = np.empty(samples)
    tau = np.empty(samples)
    gap2 = np.empty(samples)
    keys = np.empty(64)
    items = np.empty(64, np.int64)
    for q in range(rows.shape[0]):
        a = rows[q]
        x, y = intruders[g, a, 0], intruders[g, a, 1]
        rho = math.hypot(x, y) / radius
        psi_a = math.atan2(y, x)
        half = math.acos(min(1.0 / rho, 1.0)) * (1.0 - 1e-6) if rho > 1.0 else 0.0
        for s in range(samples):
            off = 0.0 if samples == 1 else half * (2.0 * s / (samples - 1) - 1.0)
            bx[s] = math.cos(psi_a + off)
            by[s] = math.sin(psi_a + off)
            tau[s] = math.sqrt(max(rho * rho + 1.0 - 2.0 * rho * math.cos(off), 0.0)) / nu
        best = math.inf
        best_i = -1
        size = 0
        keys, items, size = _push(keys, items, size, -math.inf, 0)
        while size > 0:
            key, item, size = _pop(keys, items, size)
            if radius * key - 1e-9 * radius * (1.0 + abs(key)) > best:
                break
            if item < 0:  # a defender
                li = -item - 1
                d = alive_idx[li]
                p = _pair_payoff(defenders[g, d, 0], defenders[g, d, 1], x, y, radius, nu)
                if p < best or (p == best and d < best_i):
                    best = p
                    best_i = d
                continue
            k = item
            if left[k] < 0:
                for t in range(start[k], stop[k]):
                    li = perm[t]
                    for s in range(samples):
                        dx = unit[li, 0] - bx[s]
                        dy = unit[li, 1] - by[s]
                        dz = unit[li, 2]
                        gap2[s] = dx * dx + dy * dy + dz * dz
                    keys, items, size = _push(
                        keys, items, size, _bound(gap2, bx, by, tau, samples), -li - 1
                    )
                continue
            for child in (left[k], right[k]):
                for s in range(samples):
                    gap2[s] = _box_gap2(lo, hi, child, bx[s], by[s], 0.0)
                keys, items, size = _push(
                    keys, items, size, _bound(gap2, bx, by, tau, samples), child
                )
        index[g, a] = best_i
        value[g, a] = best


def threat_argmin(
    defenders: np.ndarray,
    intruders: np.ndarray,
    defender_alive: np.ndarray,
    rows: np.ndarray,
    radius: float,
    speed_ratio: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Most threatening alive defender of each intruder in ``rows`` (``(B, M)`` bool).

    Equal to ``lazy_argmin(..., allowed=rows & alive defenders, over="defenders")`` (lowest
    payoff, ties to the lowest index), visiting only the tree boxes whose lower bound does not
    exceed the best payoff found. Returns two ``(B, M)`` arrays, ``-1`` and ``inf`` outside
    ``rows`` or without an alive defender.
    """
    b, m = rows.shape
    index = np.full((b, m), -1, dtype=np.int64)
    value = np.full((b, m), np.inf)
    defenders = np.ascontiguousarray(defenders, dtype=float)
    intruders = np.ascontiguousarray(intruders, dtype=float)
    for g in range(b):
        di = np.flatnonzero(defender_alive[g])
        aj = np.flatnonzero(rows[g])
        if di.size == 0 or aj.size == 0:
            continue
        unit = np.ascontiguousarray(dome_to_cartesian(defenders[g, di], 1.0))
        tree = _build_tree(unit)
        _threat_tree(
            defenders,
            intruders,
            g,
            di.astype(np.int64),
            unit,
            tree,
            aj.astype(np.int64),
            float(radius),
            float(speed_ratio),
            ARC_SAMPLES,
            index,
            value,
        )
    return index, value


def nearest_in_azimuth(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    field_of_view: float,
    sensing_range: float,
    k: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` sensed intruders of each defender nearest its azimuth, nearest first (ties:
    lower index), with their validity mask; invalid slots hold ``0``.

    Equal to ``argsort(where(sensed, |wrap(psi_A - psi_D)|, inf), stable)[..., :k]`` of the
    dense reference (:func:`~perimeter_defense.sim.perception.nearest_in_azimuth_reference`):
    the intruders of a game sorted by azimuth once, each defender walks outward from its own
    azimuth on both sides, so it visits its ``k`` answers and the unsensed ones between.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)`` -> two ``(B, N, k)`` arrays.
    """
    b, n = defenders.shape[:2]
    nearest = np.zeros((b, n, k), dtype=np.int64)
    valid = np.zeros((b, n, k), dtype=bool)
    half_fov = field_of_view / 2
    for g in range(b):
        di = np.flatnonzero(defender_alive[g])
        ai = np.flatnonzero(intruder_alive[g])
        if di.size == 0 or ai.size == 0 or k == 0:
            continue
        psi_a = np.arctan2(intruders[g, ai, 1], intruders[g, ai, 0])
        by_azimuth = np.argsort(psi_a, kind="stable")
        normal, ground, _ = _ground_frame(defenders[g, di], radius)
        index = np.full((di.size, k), -1, dtype=np.int64)
        _azimuth_walk(
            np.ascontiguousarray(defenders[g, di, 0]),
            normal,
            ground,
            np.ascontiguousarray(intruders[g, ai[by_azimuth]]),
            np.ascontiguousarray(psi_a[by_azimuth]),
            ai[by_azimuth],
            k,
            float(np.cos(half_fov)),
            bool(half_fov >= np.pi),
            float(sensing_range),
            index,
        )
        nearest[g, di] = np.maximum(index, 0)
        valid[g, di] = index >= 0
    return nearest, valid


@numba.njit(cache=True)
def _wrapped_gap(a, b):
    # |wrap_angle(a - b)| with wrap_angle's own formula (geometry.py), so ties agree exactly
    return abs(np.pi - np.mod(np.pi - (a - b), 2 * np.pi))


@numba.njit(cache=True)
def _azimuth_walk(
    psi_d, normal, ground, points, psi_sorted, ai, k, cos_half, full_view, srange, index
):
    m = psi_sorted.shape[0]
    gap = np.empty(m)
    who = np.empty(m, dtype=np.int64)
    for i in range(psi_d.shape[0]):
        hi = np.searchsorted(psi_sorted, psi_d[i])
        lo = hi - 1
        taken = 0
        last = np.inf
        for _ in range(m):
            # the nearer head of the two walks (equal gaps: the lower intruder index)
            tl, th = lo % m, hi % m
            gl, gh = _wrapped_gap(psi_sorted[tl], psi_d[i]), _wrapped_gap(psi_sorted[th], psi_d[i])
            if gl < gh or (gl == gh and ai[tl] < ai[th]):
                t, g = tl, gl
                lo -= 1
            else:
                t, g = th, gh
                hi += 1
            if taken >= k and g > last:
                break  # past the k-th gap: only ties with it could still enter
            o0 = points[t, 0] - ground[i, 0]
            o1 = points[t, 1] - ground[i, 1]
            along = o0 * normal[i, 0] + o1 * normal[i, 1]
            gd = np.hypot(o0, o1)
            if not full_view and not (along >= gd * cos_half - 1e-12 * (1 + gd)):
                continue
            if not gd <= srange:
                continue
            gap[taken] = g
            who[taken] = ai[t]
            taken += 1
            last = g
        # the reference's order on what was kept: by gap, ties by index
        keep = who[:taken]
        order = np.argsort(keep, kind="mergesort")
        order = order[np.argsort(gap[:taken][order], kind="mergesort")]
        for s in range(min(k, taken)):
            index[i, s] = keep[order[s]]
