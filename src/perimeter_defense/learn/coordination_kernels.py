"""Compiled kernels of the coordination network's inference pass (``CoordinationNetwork.decide``).

``match_triples`` finds the (edge, receiver slot, sender slot) triples whose candidates lie
within six kernel widths, in the order of the reference's ``torch.nonzero``; ``edge_pool``
sums the edge network's hidden units over those triples without forming a row per triple.
Both are checked through ``decide`` against ``forward`` in ``tests/test_coordination.py``.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _walk_triples(cpos, cmask, src, dst, sigma, pe, slot, srow, ph):  # pragma: no cover
    # visit the (edge, a, b) triples with receiver slot a and sender slot b within 6 sigma, in
    # row-major order; store them where the arrays have room; return how many there are
    f = cmask.shape[1]
    cut2 = np.float32((6.0 * sigma) ** 2)
    two_s2 = np.float32(2.0 * sigma**2)
    k = 0
    for e in range(src.shape[0]):
        s, d = src[e], dst[e]
        for a in range(f):
            if not cmask[d, a]:
                continue
            for b in range(f):
                if not cmask[s, b]:
                    continue
                dx = cpos[d, a, 0] - cpos[s, b, 0]
                dy = cpos[d, a, 1] - cpos[s, b, 1]
                d2 = dx * dx + dy * dy
                if d2 < cut2:
                    if k < pe.shape[0]:
                        pe[k] = e
                        slot[k] = d * f + a
                        srow[k] = s * f + b
                        ph[k] = np.float32(math.exp(-d2 / two_s2))
                    k += 1
    return k


def match_triples(cpos, cmask, src, dst, sigma):
    """The (edge, a, b) triples of ``CoordinationNetwork._matches`` in its (row-major) order,
    as the edge, the flat receiver and sender rows (``node * F + slot``) and the kernel weight:
    one compiled pass to count them, one to fill them."""
    none = np.empty(0, np.int64)
    total = _walk_triples(cpos, cmask, src, dst, sigma, none, none, none, np.empty(0, np.float32))
    pe, slot, srow = (np.empty(total, np.int64) for _ in range(3))
    ph = np.empty(total, np.float32)
    _walk_triples(cpos, cmask, src, dst, sigma, pe, slot, srow, ph)
    return pe, slot, srow, ph


@numba.njit(cache=True)
def edge_pool(a, bias, g, ph, srow, pe, slot, out):  # pragma: no cover - compiled
    # out[slot[p]] += ph[p] * relu(ph[p] * (a[srow[p]] + bias) + g[pe[p]]), fused over the
    # P triples so that no (P, h) array is formed
    h = a.shape[1]
    for p in range(ph.shape[0]):
        q = ph[p]
        s, e, o = srow[p], pe[p], slot[p]
        for k in range(h):
            v = q * (a[s, k] + bias[k]) + g[e, k]
            if v > 0.0:
                out[o, k] += q * v
