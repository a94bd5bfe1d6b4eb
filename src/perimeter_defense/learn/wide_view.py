"""The wide view: everything a defender senses, as a fixed-size picture of the perimeter.

The paper's perception keeps a defender's ``N_A^f = 10`` nearest sensed intruders (paper
section 3.2). At N = 1000 a defender senses about 400 intruders, and the expert's target lies
outside its ten nearest nine times in ten, a median 6.4 m along the perimeter: what it needs to
know is where along the perimeter the intruders are that it could still stop. The wide view
is a histogram of every intruder it senses (its own field of view, no other information),
binned by the arc from the defender to the intruder's azimuth and by the intruder's distance
to the perimeter, both in metres, so a local situation reads the same at every team size.

Arc bins are uniform in ``sign(a) log(1 + |a| / 1 m)`` over ``|a| <= LENGTH_CLIP``: fine near
the defender (0.6 m), coarse far away (10 m at 40 m). Per arc bin:

- the count of intruders in each distance band (:data:`DISTANCE_BANDS`, metres);
- the count the defender would reach first at the perimeter point at the intruder's azimuth
  (its great-circle time there below the intruder's radial time: a cheap proxy of ``p* < 0``,
  paper eq. 3, without one solver call per sensed pair).

Then two numbers for the defender: the total it senses and its height over the ground. Every
count enters as ``log(1 + count)``. Baselines ``random`` and ``greedy`` already choose among
every intruder they sense, so this view gives the learned policy nothing they lack.
"""

from __future__ import annotations

import numba
import numpy as np

from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.perception import Observation

#: Arc bins around the perimeter, and the farthest arc they cover (metres).
ARC_BINS = 16
ARC_CLIP = 50.0
#: Upper edges of the bands of distance to the perimeter, ``r - R`` (metres); the last band is
#: everything farther.
DISTANCE_BANDS = (1.0, 3.0, 8.0, 20.0)
#: Channels per arc bin: one per distance band, then the reachable count.
PER_BIN = len(DISTANCE_BANDS) + 2
WIDE_CHANNELS = ARC_BINS * PER_BIN + 2
#: Inner edges of the arc bins on one side, in |arc| (metres): where ``log(1 + |a|)`` crosses
#: a bin boundary.
ARC_EDGES = np.expm1(np.arange(1, ARC_BINS // 2) * np.log1p(ARC_CLIP) / (ARC_BINS // 2))


def arc_bins(arc: np.ndarray) -> np.ndarray:
    """Bin of each arc length (metres, signed), ``0 .. ARC_BINS - 1``."""
    top = np.log1p(ARC_CLIP)
    u = np.sign(arc) * np.log1p(np.minimum(np.abs(arc), ARC_CLIP))
    return np.clip(((u + top) / (2 * top) * ARC_BINS).astype(np.int64), 0, ARC_BINS - 1)


def wide_view(game: Game, obs: Observation) -> np.ndarray:
    """``(B, N, WIDE_CHANNELS)`` float32: the histogram of each defender's sensed intruders
    (zeros for a dead defender). A compiled loop over the pairs where the game senses as the
    default perception does (field of view ``pi``, unlimited range); otherwise, and as the
    reference, :func:`wide_view_reference`."""
    cfg = game.perception_config
    if cfg.field_of_view != np.pi or np.isfinite(cfg.sensing_range):
        return wide_view_reference(game, obs)
    b, n = game.defender_alive.shape
    counts = np.zeros((b, n, WIDE_CHANNELS))
    x, y = game.intruders[..., 0], game.intruders[..., 1]
    azimuth = np.arctan2(y, x)
    dist = np.hypot(x, y) - game.radius
    # the defender reaches the perimeter point first iff R arccos(cos(phi) cos(theta)) / v_D <
    # dist / v_A, i.e. cos(phi) cos(theta) > cos(v_D dist / (v_A R)) while that angle is < pi
    angle = dist * game.config.defender_speed / game.config.intruder_speed / game.radius
    threshold = np.where(angle < np.pi, np.cos(np.minimum(angle, np.pi)), -np.inf)
    _histogram(
        np.ascontiguousarray(game.defenders, dtype=np.float64),
        np.ascontiguousarray(azimuth),
        np.ascontiguousarray(dist),
        np.ascontiguousarray(1.0 / np.maximum(dist + game.radius, 1e-300)),
        np.ascontiguousarray(threshold),
        np.ascontiguousarray(game.intruders, dtype=np.float64),
        game.defender_alive,
        game.intruder_alive,
        float(game.radius),
        ARC_EDGES,
        np.asarray(DISTANCE_BANDS, dtype=np.float64),
        counts,
    )
    return _finish(game, counts)


def _finish(game: Game, counts: np.ndarray) -> np.ndarray:
    """Counts to the view: ``log(1 + count)``, the height, zeros for the dead."""
    out = np.log1p(counts)
    out[..., -1] = game.radius * np.sin(game.defenders[..., 1])
    out[~game.defender_alive] = 0.0
    return out.astype(np.float32)


@numba.njit(cache=True)
def _histogram(
    defenders, azimuth, dist, inv_r, threshold, intruders, d_alive, i_alive, r, edges, bands, out
):  # pragma: no cover - compiled
    # the pair loop of wide_view_reference, fused: sensing (FOV pi: (x - g) . n >= 0), arc
    # bin (counting the edges |arc| has passed), distance band and the reachable test
    half = ARC_BINS // 2
    for g in range(defenders.shape[0]):
        for i in range(defenders.shape[1]):
            if not d_alive[g, i]:
                continue
            psi, phi = defenders[g, i, 0], defenders[g, i, 1]
            c, s, cphi = np.cos(psi), np.sin(psi), np.cos(phi)
            gx, gy = r * cphi * c, r * cphi * s
            total = 0.0
            for j in range(intruders.shape[1]):
                if not i_alive[g, j]:
                    continue
                x, y = intruders[g, j, 0], intruders[g, j, 1]
                if (x - gx) * c + (y - gy) * s < 0.0:
                    continue
                total += 1.0
                theta = azimuth[g, j] - psi
                if theta > np.pi:
                    theta -= 2 * np.pi
                elif theta <= -np.pi:
                    theta += 2 * np.pi
                a = abs(theta) * r
                passed = 0
                while passed < edges.shape[0] and a >= edges[passed]:
                    passed += 1
                k = half + passed if theta >= 0 else half - 1 - passed
                band = 0
                while band < bands.shape[0] and dist[g, j] >= bands[band]:
                    band += 1
                out[g, i, k * PER_BIN + band] += 1.0
                # cos(theta) = cos(psi_A) cos(psi) + sin(psi_A) sin(psi), with no cos call
                if cphi * (x * c + y * s) * inv_r[g, j] > threshold[g, j]:
                    out[g, i, k * PER_BIN + PER_BIN - 1] += 1.0
            out[g, i, WIDE_CHANNELS - 2] = total


def wide_view_reference(game: Game, obs: Observation) -> np.ndarray:
    """:func:`wide_view` from the observation's sensed pairs, array by array (any
    perception; the reference the compiled loop is tested against)."""
    b, n = game.defender_alive.shape
    out = np.zeros((b * n, WIDE_CHANNELS), dtype=np.float64)
    gi, di, ji = np.nonzero(obs.sensed)
    r = game.radius
    if gi.size:
        psi, phi = game.defenders[gi, di, 0], game.defenders[gi, di, 1]
        x = game.intruders[gi, ji]
        theta = wrap_angle(np.arctan2(x[:, 1], x[:, 0]) - psi)
        dist = np.hypot(x[:, 0], x[:, 1]) - r
        band = np.searchsorted(np.asarray(DISTANCE_BANDS), dist, side="right")
        cfg = game.config
        # great-circle time to the perimeter point at the intruder's azimuth against the
        # intruder's straight run to the perimeter (rules section 2)
        tau_d = r * np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0)) / cfg.defender_speed
        first = tau_d < dist / cfg.intruder_speed
        row = gi * n + di
        base = arc_bins(theta * r) * PER_BIN
        slots = row * WIDE_CHANNELS + base
        size = out.size
        out += np.bincount(slots + band, minlength=size).reshape(out.shape)
        out += np.bincount(slots[first] + PER_BIN - 1, minlength=size).reshape(out.shape)
    counts = out.reshape(b, n, WIDE_CHANNELS)
    counts[..., -2] = obs.sensed.sum(-1)
    return _finish(game, counts)
