"""Payoff matrices of whole teams, and the searches over them that a game step needs.

Every pair's payoff ``p*`` (paper eq. 3) comes from the one-on-one solver; the kernels here
fuse it over ``(B, N, M)`` pairs, skip pairs that a cheap bound already decides, and find each
row's or column's minimum without forming the whole matrix where they can.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from perimeter_defense.errors import (
    PerimeterDefenseError,
    check_shape,
)
from perimeter_defense.sim.solver import PARALLEL_THRESHOLD, solve_relative, validate_pairs


@numba.njit(cache=True, inline="always")
def _matrix_row(phi_d, psi_d, psi_a, rho, allowed, nu, negative_only, theta_out, p_out, g, i):
    # one row (game g, defender i) of the pairwise solve
    cos_phi = math.cos(phi_d[g, i])
    for j in range(psi_a.shape[1]):
        if not allowed[g, i, j]:
            theta_out[g, i, j] = math.nan
            p_out[g, i, j] = math.inf
            continue
        rel = psi_a[g, j] - psi_d[g, i]
        rel = math.pi - ((math.pi - rel) % (2.0 * math.pi))
        if negative_only:
            # radial payoff: a lower bound on p*; a pair it already rules out is not solved
            bound = math.acos(cos_phi * math.cos(rel)) - max(rho[g, j] - 1.0, 0.0) / nu
            if bound >= 0.0:
                theta_out[g, i, j] = math.nan
                p_out[g, i, j] = math.inf
                continue
        theta, p = solve_relative(cos_phi, rel, rho[g, j], nu)
        azimuth = psi_d[g, i] + theta
        theta_out[g, i, j] = math.pi - ((math.pi - azimuth) % (2.0 * math.pi))
        p_out[g, i, j] = p


@numba.njit(cache=True)
def _matrix_serial(phi_d, psi_d, psi_a, rho, allowed, nu, negative_only, theta_out, p_out):
    for g in range(phi_d.shape[0]):
        for i in range(phi_d.shape[1]):
            _matrix_row(
                phi_d, psi_d, psi_a, rho, allowed, nu, negative_only, theta_out, p_out, g, i
            )


@numba.njit(cache=True, parallel=True)
def _matrix_parallel(phi_d, psi_d, psi_a, rho, allowed, nu, negative_only, theta_out, p_out):
    b, n = phi_d.shape
    for row in numba.prange(b * n):
        _matrix_row(
            phi_d,
            psi_d,
            psi_a,
            rho,
            allowed,
            nu,
            negative_only,
            theta_out,
            p_out,
            row // n,
            row % n,
        )


def solve_matrix(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    speed_ratio: float = 1.0,
    allowed: np.ndarray | None = None,
    negative_only: bool = False,
    parallel: bool | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Breaching azimuth and payoff of every defender-intruder pair of a batch, fused.

    The batch-first fast path behind :func:`payoff_matrix` and the game: one compiled loop
    over pairs, no broadcast copies. Inputs are not validated.

    Args:
        allowed: pairs to solve; the others get NaN azimuth and ``+inf`` payoff.
        negative_only: skip pairs whose radial lower bound shows ``p* >= 0`` (they get
            ``+inf``): all the expert needs.
        parallel: use every core; default: above ``PARALLEL_THRESHOLD`` pairs.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)``, allowed ``(B, N, M)``; returns two
        ``(B, N, M)`` arrays (azimuth in ``(-pi, pi]``, payoff in time units with ``v_D = 1``).
    """
    b, n = defenders.shape[:2]
    m = intruders.shape[1]
    if allowed is None:
        allowed = np.ones((b, n, m), dtype=np.bool_)
    theta = np.empty((b, n, m))
    payoff = np.empty((b, n, m))
    if parallel is None:
        parallel = b * n * m > PARALLEL_THRESHOLD
    kernel = _matrix_parallel if parallel else _matrix_serial
    kernel(
        np.ascontiguousarray(defenders[..., 1], dtype=float),
        np.ascontiguousarray(defenders[..., 0], dtype=float),
        np.ascontiguousarray(np.arctan2(intruders[..., 1], intruders[..., 0])),
        np.ascontiguousarray(np.hypot(intruders[..., 0], intruders[..., 1]) / radius),
        np.ascontiguousarray(allowed, dtype=np.bool_),
        float(speed_ratio),
        bool(negative_only),
        theta,
        payoff,
    )
    payoff *= radius
    return theta, payoff


@numba.njit(cache=True)
def _radial_bound_flat(psi_d, phi_d, psi_a, rho, nu, out):
    # payoff at theta = psi, a lower bound on the optimum p* (the intruder may do better)
    for i in range(psi_d.shape[0]):
        rel = psi_a[i] - psi_d[i]
        out[i] = math.acos(math.cos(phi_d[i]) * math.cos(rel)) - max(rho[i] - 1.0, 0.0) / nu


@numba.njit(cache=True)
def _pair_payoff(psi_d: float, phi_d: float, x: float, y: float, radius: float, nu: float) -> float:
    rel = math.atan2(y, x) - psi_d
    rel = math.pi - ((math.pi - rel) % (2.0 * math.pi))
    _, p = solve_relative(math.cos(phi_d), rel, math.hypot(x, y) / radius, nu)
    return radius * p


@numba.njit(cache=True)
def _lazy_argmin_flat(defenders, intruders, allowed, radius, nu, over_defenders, index, value):
    # rows: (game, intruder) when over_defenders else (game, defender); see lazy_argmin
    b, n, m = allowed.shape
    outer = m if over_defenders else n
    inner = n if over_defenders else m
    for g in range(b):
        for o in range(outer):
            best = math.inf
            best_i = -1
            # lower bounds first, so the exact solve runs only where it can change the answer
            bounds = np.full(inner, math.inf)
            for i in range(inner):
                d = i if over_defenders else o
                a = o if over_defenders else i
                if allowed[g, d, a]:
                    x, y = intruders[g, a, 0], intruders[g, a, 1]
                    rel = math.atan2(y, x) - defenders[g, d, 0]
                    rho = math.hypot(x, y) / radius
                    bounds[i] = radius * (
                        math.acos(math.cos(defenders[g, d, 1]) * math.cos(rel))
                        - max(rho - 1.0, 0.0) / nu
                    )
            for i in np.argsort(bounds, kind="mergesort"):
                if bounds[i] == math.inf or bounds[i] > best:
                    break
                d = i if over_defenders else o
                a = o if over_defenders else i
                p = _pair_payoff(
                    defenders[g, d, 0],
                    defenders[g, d, 1],
                    intruders[g, a, 0],
                    intruders[g, a, 1],
                    radius,
                    nu,
                )
                if p < best or (p == best and i < best_i):
                    best = p
                    best_i = i
            index[g, o] = best_i
            value[g, o] = best


def lazy_argmin(
    defenders: np.ndarray,
    intruders: np.ndarray,
    allowed: np.ndarray,
    radius: float,
    speed_ratio: float = 1.0,
    over: str = "defenders",
) -> tuple[np.ndarray, np.ndarray]:
    """Argmin of the payoff ``p*`` over allowed pairs, solving only pairs that can win.

    The radial payoff (``theta = psi``) is a lower bound on ``p*``; pairs are visited in order
    of that bound and the scan stops once the bound exceeds the best exact payoff. Equals
    ``argmin(where(allowed, payoff_matrix(...), inf))`` along the chosen axis, ties to the
    lowest index, ``-1`` and ``inf`` where nothing is allowed.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)``, allowed ``(B, N, M)``; returns index
        and value of shape ``(B, M)`` for ``over="defenders"`` (each intruder's most threatening
        defender) or ``(B, N)`` for ``over="intruders"`` (each defender's lowest-payoff intruder).
    """
    over_defenders = over == "defenders"
    b, n, m = allowed.shape
    shape = (b, m) if over_defenders else (b, n)
    index = np.empty(shape, dtype=np.int64)
    value = np.empty(shape)
    _lazy_argmin_flat(
        np.ascontiguousarray(defenders, dtype=float),
        np.ascontiguousarray(intruders, dtype=float),
        np.ascontiguousarray(allowed, dtype=np.bool_),
        float(radius),
        float(speed_ratio),
        over_defenders,
        index,
        value,
    )
    return index, value


def negative_payoffs(
    defenders: np.ndarray,
    intruders: np.ndarray,
    allowed: np.ndarray,
    radius: float,
    speed_ratio: float = 1.0,
) -> np.ndarray:
    """Payoff of every allowed pair that can be negative, ``+inf`` elsewhere.

    Exactly what the expert needs: pairs whose radial lower bound is already ``>= 0`` cannot
    be strongly assigned and are not solved.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)``, allowed ``(B, N, M)`` -> ``(B, N, M)``.
    """
    return solve_matrix(defenders, intruders, radius, speed_ratio, allowed, negative_only=True)[1]


def _matrix(defenders, intruders, radius: float, speed_ratio: float):
    defenders = np.asarray(defenders, dtype=float)
    intruders = np.asarray(intruders, dtype=float)
    check_shape("defenders", defenders, 2)
    check_shape("intruders", intruders, 2)
    validate_pairs(defenders, intruders, radius, speed_ratio)
    try:
        lead = np.broadcast_shapes(defenders.shape[:-2], intruders.shape[:-2])
    except ValueError:
        raise PerimeterDefenseError(
            f"defender and intruder batches do not broadcast: {defenders.shape} vs "
            f"{intruders.shape}"
        ) from None
    n, m = defenders.shape[-2], intruders.shape[-2]
    batch = int(np.prod(lead, dtype=np.int64))
    d = np.broadcast_to(defenders, lead + (n, 2)).reshape(batch, n, 2)
    a = np.broadcast_to(intruders, lead + (m, 2)).reshape(batch, m, 2)
    theta, payoff = solve_matrix(d, a, radius, speed_ratio)
    return theta.reshape(lead + (n, m)), payoff.reshape(lead + (n, m))


def payoff_matrix(
    defenders: np.ndarray, intruders: np.ndarray, radius: float, speed_ratio: float = 1.0
) -> np.ndarray:
    """Payoff ``p*`` of every defender-intruder pair (paper eq. 3 at the optimal breaching point).

    Shapes:
        defenders: ``(..., n, 2)`` of ``[azimuth, elevation]``; intruders: ``(..., m, 2)`` of
        ground ``[x, y]``; returns ``(..., n, m)``. Negative: the defender wins the pair.
    """
    return _matrix(defenders, intruders, radius, speed_ratio)[1]


def breaching_azimuths(
    defenders: np.ndarray, intruders: np.ndarray, radius: float, speed_ratio: float = 1.0
) -> np.ndarray:
    """Absolute azimuth of the optimal breaching point of every pair.

    Shapes:
        as :func:`payoff_matrix`; returns ``(..., n, m)`` in ``(-pi, pi]``.
    """
    return _matrix(defenders, intruders, radius, speed_ratio)[0]


def radial_payoff_bound(
    defenders: np.ndarray, intruders: np.ndarray, radius: float, speed_ratio: float = 1.0
) -> np.ndarray:
    """Cheap lower bound on ``p*``: the payoff if the intruder ran radially (``theta = psi``).

    Used to skip the full solve for pairs that cannot be negative. Shapes: as
    :func:`solve_pairs` (element-wise, broadcast).
    """
    defenders = np.asarray(defenders, dtype=float)
    intruders = np.asarray(intruders, dtype=float)
    shape = np.broadcast_shapes(defenders.shape[:-1], intruders.shape[:-1])
    psi_d = np.broadcast_to(defenders[..., 0], shape).ravel()
    phi_d = np.broadcast_to(defenders[..., 1], shape).ravel()
    psi_a = np.broadcast_to(np.arctan2(intruders[..., 1], intruders[..., 0]), shape).ravel()
    rho = np.broadcast_to(np.hypot(intruders[..., 0], intruders[..., 1]) / radius, shape).ravel()
    out = np.empty(psi_d.shape[0])
    _radial_bound_flat(
        np.ascontiguousarray(psi_d),
        np.ascontiguousarray(phi_d),
        np.ascontiguousarray(psi_a),
        np.ascontiguousarray(rho),
        float(speed_ratio),
        out,
    )
    return (radius * out).reshape(shape)


# ----------------------------------------------------------------------------------------
# sparse searches: the same argmin over explicit lists of pairs (see spatial.py)


@numba.njit(cache=True)
def _csr_argmin(defenders, intruders, game, owner, indptr, indices, radius, nu, over, index, value):
    # row r: game[r], owner[r] (an intruder if over defenders, else a defender); its entries
    # indices[indptr[r]:indptr[r + 1]] are the other side. Same bounds and ties as
    # _lazy_argmin_flat, so the same answer.
    for r in range(indptr.shape[0] - 1):
        g = game[r]
        o = owner[r]
        lo = indptr[r]
        count = indptr[r + 1] - lo
        bounds = np.full(count, math.inf)
        for t in range(count):
            i = indices[lo + t]
            d = i if over else o
            a = o if over else i
            x, y = intruders[g, a, 0], intruders[g, a, 1]
            rel = math.atan2(y, x) - defenders[g, d, 0]
            rho = math.hypot(x, y) / radius
            bounds[t] = radius * (
                math.acos(math.cos(defenders[g, d, 1]) * math.cos(rel)) - max(rho - 1.0, 0.0) / nu
            )
        best = math.inf
        best_i = -1
        for t in np.argsort(bounds, kind="mergesort"):
            if bounds[t] == math.inf or bounds[t] > best:
                break
            i = indices[lo + t]
            d = i if over else o
            a = o if over else i
            p = _pair_payoff(
                defenders[g, d, 0],
                defenders[g, d, 1],
                intruders[g, a, 0],
                intruders[g, a, 1],
                radius,
                nu,
            )
            if p < best or (p == best and i < best_i):
                best = p
                best_i = i
        index[r] = best_i
        value[r] = best


def csr_argmin(
    defenders: np.ndarray,
    intruders: np.ndarray,
    game: np.ndarray,
    owner: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    radius: float,
    speed_ratio: float = 1.0,
    over: str = "defenders",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lazy_argmin` over explicit lists: row ``r`` is agent ``owner[r]`` of game
    ``game[r]`` and its allowed partners are ``indices[indptr[r]:indptr[r + 1]]`` (defenders
    if ``over="defenders"``, else intruders). Returns index and value per row (``-1``, ``inf``
    for an empty row); equal to the dense search on the same allowed pairs.
    """
    rows = np.asarray(indptr).shape[0] - 1
    index = np.empty(rows, dtype=np.int64)
    value = np.empty(rows)
    _csr_argmin(
        np.ascontiguousarray(defenders, dtype=float),
        np.ascontiguousarray(intruders, dtype=float),
        np.ascontiguousarray(game, dtype=np.int64),
        np.ascontiguousarray(owner, dtype=np.int64),
        np.ascontiguousarray(indptr, dtype=np.int64),
        np.ascontiguousarray(indices, dtype=np.int64),
        float(radius),
        float(speed_ratio),
        over == "defenders",
        index,
        value,
    )
    return index, value
