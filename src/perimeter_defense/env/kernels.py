"""Compiled kernels of the environments' hot path: perception and the intruders' opponents.

An environment step needs every defender's perception and every intruder's opponent, for
``B`` small games at once. :func:`~perimeter_defense.sim.perception.observe` and
:meth:`~perimeter_defense.sim.game.Game.intruder_opponents` compute them with whole-array
NumPy operations, whose fixed cost per call dominates at ``N = 10``; the kernels here compute
the same quantities in one compiled pass per game. They follow the dense reference path of
the simulator (``tests/test_env_kernels.py`` checks them against it on random states); above
the sizes where the simulator goes sparse the environments call the simulator instead.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from perimeter_defense.sim.perception import (
    SPARSE_PAIRS_ABOVE,
    SPARSE_PERCEPTION_ABOVE,
    Observation,
    PerceptionConfig,
    sparse_path,
)
from perimeter_defense.sim.solver import solve_relative


def perceive(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    config: PerceptionConfig,
    game=None,
) -> Observation:
    """Perception of every defender: the per-defender arrays of
    :func:`~perimeter_defense.sim.perception.observe`'s :class:`Observation`, equal to them
    (neighbour slots ``-1`` padded), without its sensed sets and graphs.

    ``game``: the :class:`~perimeter_defense.sim.game.Game` holding these arrays; above the
    size where perception goes sparse its own ``observation()`` is used instead.
    """
    b, n = defender_alive.shape
    m = intruder_alive.shape[1]
    fa, fd = config.n_intruder_features, config.n_defender_features
    if game is not None and sparse_path(n * m, SPARSE_PERCEPTION_ABOVE):
        obs = game.observation()
        return Observation(
            obs.candidates,
            obs.candidate_mask,
            obs.intruder_features,
            np.where(obs.neighbour_mask, obs.neighbours, -1),
            obs.neighbour_mask,
            obs.defender_features,
        )
    out = Observation(
        np.full((b, n, fa), -1, dtype=np.int64),
        np.zeros((b, n, fa), dtype=np.bool_),
        np.zeros((b, n, fa, 3)),
        np.full((b, n, fd), -1, dtype=np.int64),
        np.zeros((b, n, fd), dtype=np.bool_),
        np.zeros((b, n, fd, 3)),
    )
    half_fov = config.field_of_view / 2
    _perceive(
        np.ascontiguousarray(defenders, dtype=np.float64),
        np.ascontiguousarray(intruders, dtype=np.float64),
        float(radius),
        np.ascontiguousarray(defender_alive, dtype=np.bool_),
        np.ascontiguousarray(intruder_alive, dtype=np.bool_),
        half_fov >= math.pi,
        math.cos(half_fov),
        float(config.sensing_range),
        float(config.communication_range),
        out.candidates,
        out.candidate_mask,
        out.intruder_features,
        out.neighbours,
        out.neighbour_mask,
        out.defender_features,
    )
    return out


@numba.njit(cache=True)
def _wrap(angle: float) -> float:
    return math.pi - ((math.pi - angle) % (2.0 * math.pi))


@numba.njit(cache=True)
def _k_smallest(values, k, out):
    # indices of the k smallest finite values, ascending, ties to the lower index (a stable
    # argsort's first k); returns how many were finite
    taken = np.zeros(values.shape[0], dtype=np.bool_)
    count = 0
    for s in range(k):
        best, best_j = math.inf, -1
        for j in range(values.shape[0]):
            if not taken[j] and values[j] < best:
                best, best_j = values[j], j
        if best_j < 0:
            break
        taken[best_j] = True
        out[s] = best_j
        count += 1
    return count


@numba.njit(cache=True)
def _perceive(
    defenders,
    intruders,
    radius,
    d_alive,
    a_alive,
    all_round,
    cos_half_fov,
    sensing_range,
    comm_range,
    candidates,
    cand_mask,
    features,
    neighbours,
    n_mask,
    d_features,
):
    b, n = d_alive.shape
    m = a_alive.shape[1]
    fa = candidates.shape[2]
    fd = neighbours.shape[2]
    k_a = min(fa, m)
    k_d = min(fd, max(n - 1, 0))
    dist = np.empty(m)
    ddist = np.empty(n)
    slots = np.empty(max(k_a, 1), dtype=np.int64)
    rel = np.empty(max(k_a, 1))
    nslots = np.empty(max(k_d, 1), dtype=np.int64)
    xyz = np.empty((n, 3))
    psi_a = np.empty(m)
    r_a = np.empty(m)
    scale = max(comm_range, 1e-12)
    for g in range(b):
        for j in range(m):
            psi_a[j] = math.atan2(intruders[g, j, 1], intruders[g, j, 0])
            r_a[j] = math.hypot(intruders[g, j, 0], intruders[g, j, 1])
        for i in range(n):
            psi, phi = defenders[g, i, 0], defenders[g, i, 1]
            cp = math.cos(phi)
            xyz[i, 0] = radius * cp * math.cos(psi)
            xyz[i, 1] = radius * cp * math.sin(psi)
            xyz[i, 2] = radius * math.sin(phi)
        for i in range(n):
            psi, phi = defenders[g, i, 0], defenders[g, i, 1]
            nx, ny = math.cos(psi), math.sin(psi)
            gx, gy = radius * math.cos(phi) * nx, radius * math.cos(phi) * ny
            height = radius * math.sin(phi)
            # sensing (sim.perception.sensed_intruders): field of view, range, 3-D distance
            for j in range(m):
                dist[j] = math.inf
                if not (d_alive[g, i] and a_alive[g, j]):
                    continue
                ox, oy = intruders[g, j, 0] - gx, intruders[g, j, 1] - gy
                ground = math.hypot(ox, oy)
                if not all_round:
                    along = ox * nx + oy * ny
                    if along < ground * cos_half_fov - 1e-12 * (1 + ground):
                        continue
                if ground > sensing_range:
                    continue
                dist[j] = math.sqrt(ground**2 + height**2)
            count = _k_smallest(dist, k_a, slots) if k_a > 0 else 0
            # clockwise: decreasing relative azimuth (a stable insertion sort on -rel)
            for s in range(count):
                rel[s] = _wrap(psi_a[slots[s]] - psi)
            for s in range(1, count):
                key_rel, key_slot = rel[s], slots[s]
                t = s - 1
                while t >= 0 and -rel[t] > -key_rel:
                    rel[t + 1], slots[t + 1] = rel[t], slots[t]
                    t -= 1
                rel[t + 1], slots[t + 1] = key_rel, key_slot
            for s in range(count):
                candidates[g, i, s] = slots[s]
                cand_mask[g, i, s] = True
                features[g, i, s, 0] = rel[s]
                features[g, i, s, 1] = phi
                features[g, i, s, 2] = r_a[slots[s]] / radius
            # communication (sim.perception.communication_graph): nearest within r_c
            for q in range(n):
                ddist[q] = math.inf
                if q == i or not (d_alive[g, i] and d_alive[g, q]):
                    continue
                dx = xyz[i, 0] - xyz[q, 0]
                dy = xyz[i, 1] - xyz[q, 1]
                dz = xyz[i, 2] - xyz[q, 2]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                if d <= comm_range:
                    ddist[q] = d
            count = _k_smallest(ddist, k_d, nslots) if k_d > 0 else 0
            for s in range(count):
                q = nslots[s]
                neighbours[g, i, s] = q
                n_mask[g, i, s] = True
                for c in range(3):
                    d_features[g, i, s, c] = (xyz[q, c] - xyz[i, c]) / scale


def opponents(game, targets: np.ndarray) -> np.ndarray | None:
    """``(B, M)`` the defender each intruder plays against; equal to
    :meth:`~perimeter_defense.sim.game.Game.intruder_opponents`.

    ``None`` where the game's own sparse search is the faster one (it is then left to
    :meth:`Game.step`).
    """
    strategy = game.config.intruder_strategy
    b, n = game.defender_alive.shape
    m = game.intruder_alive.shape[1]
    if strategy == "radial" or n == 0:
        return np.full((b, m), -1, dtype=np.int64)
    if sparse_path(n * m, SPARSE_PAIRS_ABOVE):
        return None
    out = np.full((b, m), -1, dtype=np.int64)
    _opponents(
        np.ascontiguousarray(game.defenders, dtype=np.float64),
        np.ascontiguousarray(game.intruders, dtype=np.float64),
        game.defender_alive,
        game.intruder_alive,
        np.ascontiguousarray(targets, dtype=np.int64),
        float(game.radius),
        float(game.config.speed_ratio),
        strategy == "matched",
        out,
    )
    return out


@numba.njit(cache=True)
def _opponents(defenders, intruders, d_alive, a_alive, targets, radius, nu, matched, out):
    # per intruder, the lowest payoff (ties: lower index) over the defenders assigned to it
    # when matched and any are, else over all alive defenders. The radial payoff is a lower
    # bound: defenders are solved in order of it, until it exceeds the best payoff found.
    b, n = d_alive.shape
    m = a_alive.shape[1]
    bounds = np.empty(n)
    rels = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    for g in range(b):
        for j in range(m):
            if not a_alive[g, j]:
                continue
            x, y = intruders[g, j, 0], intruders[g, j, 1]
            psi_a = math.atan2(y, x)
            rho = math.hypot(x, y) / radius
            for rule in range(2):
                if rule == 0 and not matched:
                    continue
                count = 0
                for i in range(n):
                    if not d_alive[g, i] or (rule == 0 and targets[g, i] != j):
                        continue
                    rel = _wrap(psi_a - defenders[g, i, 0])
                    bound = (
                        math.acos(math.cos(defenders[g, i, 1]) * math.cos(rel))
                        - max(rho - 1.0, 0.0) / nu
                    )
                    rels[i], bounds[i] = rel, bound
                    t = count - 1  # insertion by bound (stable)
                    while t >= 0 and bounds[order[t]] > bound:
                        order[t + 1] = order[t]
                        t -= 1
                    order[t + 1] = i
                    count += 1
                best, best_i = math.inf, -1
                for s in range(count):
                    i = order[s]
                    if bounds[i] > best:
                        break
                    _, p = solve_relative(math.cos(defenders[g, i, 1]), rels[i], rho, nu)
                    if p < best or (p == best and i < best_i):
                        best, best_i = p, i
                if best_i >= 0:
                    out[g, j] = best_i
                    break
