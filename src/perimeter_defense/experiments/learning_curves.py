"""The learning curve of a fine-tune (``perimeter-defense finetune``'s ``log.json``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from perimeter_defense.plotting.style import save_figure

#: Iterations averaged in the running mean drawn over each size's points.
WINDOW = 5


def finetune_curve(history: Sequence[dict[str, Any]], path: str | os.PathLike) -> None:
    """Fraction caught by the fine-tune's own games per iteration and team size (points: one
    iteration's games; line: the running mean of ``WINDOW``), and the KL divergence to the
    imitation network."""
    fig = Figure(figsize=(8, 3.2), layout="constrained")
    FigureCanvasAgg(fig)
    caught, kl = fig.subplots(1, 2)
    sizes = sorted({n for h in history for n in h["caught"]}, key=int)
    x = np.array([h["iteration"] for h in history])
    for n in sizes:
        y = np.array([h["caught"].get(n, np.nan) for h in history])
        points = caught.plot(x, y, "o", ms=3, alpha=0.4)[0]
        k = min(WINDOW, len(y))
        mean = np.convolve(y, np.ones(k) / k, mode="valid")
        caught.plot(x[k - 1 :], mean, "-", color=points.get_color(), label=f"N = {n}")
    caught.set_xlabel("iteration")
    caught.set_ylabel("fraction caught (its own sampled games)")
    caught.legend(fontsize=8)
    kl.plot(x, [h["kl"] for h in history], "k-")
    kl.set_xlabel("iteration")
    kl.set_ylabel("KL(pi || pi_imitation) per decision")
    save_figure(fig, path)
