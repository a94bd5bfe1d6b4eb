"""Consistent sampling of a defender's choice: Gumbel noise fixed per (game, defender, intruder).

A policy that scores its candidates (logits ``s``) may act by a sample of ``softmax(s / T)``
instead of the argmax: ``argmax(s + T g)`` with ``g`` standard Gumbel noise is such a sample
(the Gumbel-max trick). Drawn anew at every decision, the sample switches targets back and forth;
here each defender's noise for an intruder is a pure function of a key drawn once per game, the
game, the defender and the intruder, so the same situation gives the same choice and a pursuit
is kept while the scores hold. Each defender uses only its own noise: nothing is exchanged.
Teammates that score an intruder alike still split between alike intruders, as independent
samples do, where an argmax sends all of them to the same one.

The noise is a counter-based hash (SplitMix64), computed only for the candidates asked for:
no array over all pairs, so it costs the same at N = 10,000 as at N = 10.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's step: a bijection of 64-bit words that scatters every input bit."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def pair_uniform(key: int, game: np.ndarray, defender: np.ndarray, intruder: np.ndarray):
    """Uniform numbers in the open interval (0, 1), a pure function of their arguments.

    Shapes: ``game``, ``defender``, ``intruder`` broadcast together (non-negative integers).
    """
    h = np.full(
        np.broadcast_shapes(np.shape(game), np.shape(defender), np.shape(intruder)),
        np.uint64(key % 2**64),
        dtype=np.uint64,
    )
    for part in (game, defender, intruder):
        h = _mix(h ^ np.asarray(part).astype(np.uint64))
    return ((h >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53


def pair_gumbel(key: int, game: np.ndarray, defender: np.ndarray, intruder: np.ndarray):
    """Standard Gumbel noise, a pure function of ``(key, game, defender, intruder)``."""
    return -np.log(-np.log(pair_uniform(key, game, defender, intruder)))


def candidate_gumbel(key: int, candidates: np.ndarray) -> np.ndarray:
    """Noise for every candidate slot of every defender: ``candidates`` ``(B, N, F)`` intruder
    indices (``-1`` for an empty slot, which gets 0)."""
    b, n, _ = candidates.shape
    noise = pair_gumbel(
        key,
        np.arange(b)[:, None, None],
        np.arange(n)[None, :, None],
        np.maximum(candidates, 0),
    )
    return np.where(candidates >= 0, noise, 0.0)
