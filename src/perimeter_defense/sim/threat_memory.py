"""Each intruder's most threatening defender, remembered between searches, exactly.

An intruder that no defender chases plays against its most threatening defender, the one of
lowest payoff ``p*`` (rules section 4); :func:`~perimeter_defense.sim.spatial.threat_argmin`
finds it with a tree search over all defenders, and a game repeats that search at every
decision. Agents move a centimetre a step, so the answer rarely changes: a neighbour list with
a skin, as molecular dynamics keeps one, makes the repeat cost a handful of payoffs.

Why it is exact. For a speed ratio ``nu <= 1`` the payoff is the largest, over base points
``B``, of ``R gc(d, B) - L(a, B) / nu``, where ``gc`` is the great-circle angle and ``L`` the
length of the intruder's shortest path to ``B`` outside the perimeter: past the tangent points
the intruder's extra run costs it at least what the defender gains, so the maximum lies on the
visible arc where ``L`` is the straight line (the solver's domain). Both terms are distances,
so a defender that moves ``s`` metres along the dome changes the payoff by at most ``s``, and an
intruder that moves ``s`` metres by at most ``s / nu``. A search with skin ``S`` keeps every
defender within ``S`` of the lowest payoff and a threshold ``T`` that all others reach. Later,
if the lowest payoff among the kept defenders is below ``T`` minus the largest motion since,
no other defender can reach it: the recall is the search's answer, ties to the lowest index as
there. Otherwise (or after a defender came back to life, or with ``nu > 1``) the intruder is
searched again. A test plays games with and without the memory and finds them equal.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from perimeter_defense.sim.geometry import dome_to_cartesian
from perimeter_defense.sim.payoffs import _pair_payoff
from perimeter_defense.sim.spatial import threat_argmin

#: Metres of payoff past the lowest within which a search keeps defenders (measured: about
#: 20 recalls per search at N = 1000, see docs/performance.md).
SKIN = 0.5

#: Defenders kept per intruder at most (the threshold drops to the first one left out).
KEPT = 24

#: Rounding allowance of a comparison of payoffs, relative to the radius.
_SLACK = 1e-9


@numba.njit(cache=True, inline="always")
def _drift(intruders, g, a, anchor, moved_at, moved, radius, nu):
    # the most any payoff of intruder a can have changed since its search, in metres
    x0, y0 = anchor[g, a, 0], anchor[g, a, 1]
    dx, dy = intruders[g, a, 0] - x0, intruders[g, a, 1] - y0
    run = math.hypot(dx, dy)
    # the straight run is the intruder's shortest path unless it passes the perimeter;
    # around a disc no path is longer than pi / 2 times the straight line
    u = 0.0 if run == 0.0 else min(max(-(x0 * dx + y0 * dy) / (run * run), 0.0), 1.0)
    if math.hypot(x0 + u * dx, y0 + u * dy) < radius:
        run *= 0.5 * math.pi
    return moved[g] - moved_at[g, a] + run / nu


@numba.njit(cache=True)
def _recall(
    defenders,
    intruders,
    defender_alive,
    gs,
    rows,
    members,
    bounds,
    counts,
    threshold,
    anchor,
    moved_at,
    moved,
    radius,
    nu,
    index,
    value,
    certain,
):
    solved = np.empty(members.shape[2])
    for q in range(rows.shape[0]):
        g, a = gs[q], rows[q]
        if counts[g, a] < 0:
            continue
        drift = _drift(intruders, g, a, anchor, moved_at, moved, radius, nu)
        slack = _SLACK * (radius + abs(threshold[g, a]))
        best = math.inf
        best_i = -1
        for t in range(counts[g, a]):  # about the lowest bound first
            solved[t] = math.nan
            if bounds[g, a, t] - drift - slack > best:
                continue  # it cannot reach the best now
            d = members[g, a, t]
            if not defender_alive[g, d]:
                continue
            p = _pair_payoff(
                defenders[g, d, 0],
                defenders[g, d, 1],
                intruders[g, a, 0],
                intruders[g, a, 1],
                radius,
                nu,
            )
            solved[t] = p
            if p < best or (p == best and d < best_i):
                best = p
                best_i = d
        if best_i >= 0 and best < threshold[g, a] - drift - slack:
            index[g, a] = best_i
            value[g, a] = best
            certain[q] = True
            # re-anchor here: the payoffs just solved are exact, the others' bounds and the
            # threshold lowered by the drift, so the next recall counts motion from now
            for t in range(counts[g, a]):
                if math.isnan(solved[t]):
                    bounds[g, a, t] -= drift + slack
                else:
                    bounds[g, a, t] = solved[t]
            threshold[g, a] -= drift + slack
            anchor[g, a, 0] = intruders[g, a, 0]
            anchor[g, a, 1] = intruders[g, a, 1]
            moved_at[g, a] = moved[g]


class ThreatMemory:
    """Remembered threat searches of one batch of games (see the module docstring).

    Args:
        skin: metres of payoff past the lowest that a search keeps (``0`` remembers nothing).
        kept: defenders kept per intruder at most.
    """

    def __init__(self, skin: float = SKIN, kept: int = KEPT) -> None:
        self.skin = float(skin)
        self.kept = int(kept)
        self.searched = 0
        """Intruders searched over the tree, over this memory's life."""
        self.recalled = 0
        """Intruders answered from their lists, over this memory's life."""
        self._shape: tuple[int, ...] | None = None
        self.radius: float | None = None

    def forget(self) -> None:
        """Drop every list (the next query searches all the intruders it is asked for)."""
        self._shape = None

    def _start(self, defenders: np.ndarray, intruders: np.ndarray, alive: np.ndarray) -> None:
        b, n = defenders.shape[:2]
        m = intruders.shape[1]
        self._shape = (b, n, m)
        self.members = np.zeros((b, m, self.kept), np.int64)
        self.member_payoffs = np.zeros((b, m, self.kept))
        self.counts = np.full((b, m), -1, np.int64)
        self.threshold = np.full((b, m), -np.inf)
        self.anchor = np.zeros((b, m, 2))
        self.moved_at = np.zeros((b, m))
        self.moved = np.zeros(b)
        self.last = defenders.copy()
        self.last_alive = alive.copy()

    def _note_motion(self, defenders: np.ndarray, alive: np.ndarray, radius: float) -> None:
        # the largest great-circle move of an alive defender since the last query, in metres
        # (summed over queries, at least the largest move since any earlier one)
        now = dome_to_cartesian(defenders, 1.0)
        before = dome_to_cartesian(self.last, 1.0)
        chord = np.linalg.norm(now - before, axis=-1)
        arc = 2.0 * radius * np.arcsin(np.minimum(0.5 * chord, 1.0))
        self.moved += np.where(alive, arc, 0.0).max(axis=1, initial=0.0)
        self.last = defenders.copy()
        self.last_alive = alive.copy()

    def query(
        self,
        defenders: np.ndarray,
        intruders: np.ndarray,
        defender_alive: np.ndarray,
        rows: np.ndarray,
        radius: float,
        speed_ratio: float = 1.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """What :func:`~perimeter_defense.sim.spatial.threat_argmin` returns for these
        arguments: ``(B, M)`` index and payoff of each ``rows`` intruder's most threatening
        alive defender."""
        if self.skin <= 0.0 or speed_ratio > 1.0:
            return threat_argmin(defenders, intruders, defender_alive, rows, radius, speed_ratio)
        defenders = np.ascontiguousarray(defenders, dtype=float)
        intruders = np.ascontiguousarray(intruders, dtype=float)
        shape = (*defenders.shape[:2], intruders.shape[1])
        revived = self._shape == shape and bool((defender_alive & ~self.last_alive).any())
        if self._shape != shape or revived or radius != self.radius:
            self.radius = float(radius)
            self._start(defenders, intruders, defender_alive)
        self._note_motion(defenders, defender_alive, self.radius)
        b, m = rows.shape
        index = np.full((b, m), -1, dtype=np.int64)
        value = np.full((b, m), np.inf)
        gs, aj = np.nonzero(rows)
        certain = np.zeros(gs.size, dtype=bool)
        _recall(
            defenders,
            intruders,
            defender_alive,
            gs,
            aj,
            self.members,
            self.member_payoffs,
            self.counts,
            self.threshold,
            self.anchor,
            self.moved_at,
            self.moved,
            self.radius,
            float(speed_ratio),
            index,
            value,
            certain,
        )
        self.recalled += int(certain.sum())
        again = np.zeros_like(rows)
        again[gs[~certain], aj[~certain]] = True
        if again.any():
            self.searched += int(again.sum())
            self.counts[again] = -1
            found, payoff = threat_argmin(
                defenders,
                intruders,
                defender_alive,
                again,
                radius,
                speed_ratio,
                self.skin,
                (self.members, self.member_payoffs, self.counts, self.threshold),
            )
            index = np.where(again, found, index)
            value = np.where(again, payoff, value)
            self.anchor[again] = intruders[again]
            self.moved_at[again] = np.broadcast_to(self.moved[:, None], again.shape)[again]
        return index, value
