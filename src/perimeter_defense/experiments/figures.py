"""The paper's figures as functions of result rows or recorded games (paper Figure 5-10).

Every function takes data and returns a matplotlib :class:`~matplotlib.figure.Figure` on the
Agg canvas (no pyplot state); the caller saves it. Curves are the fraction of intruders caught,
mean over trials, with a bar of the 95 % confidence interval of that mean (Student's t over
the trials); the curves of one panel are drawn a few points apart so that their bars do not
cover each other. Each policy has the colour and marker of
:data:`perimeter_defense.plotting.style.POLICY_STYLES`.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import offset_copy
from scipy import stats as scipy_stats

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments.stats import LEVEL
from perimeter_defense.experiments.tables import POLICY_ORDER, SMALL_SCALE_MAX
from perimeter_defense.plotting import events_from_result, plot_top_view
from perimeter_defense.plotting.style import policy_style

#: What the error bars of every curve figure show, for captions and axis notes.
INTERVAL_NOTE = f"bars: {LEVEL:.0%} confidence interval of the mean over trials"

#: Markers of curves that are not policies (amounts of data, numbers of intruders sensed).
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h")


def _figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _fraction(row: dict[str, Any]) -> float:
    m = row.get("n_intruders")
    m = int(m) if m is not None else int(row["team_size"])
    return int(row["captures"]) / m if m else 0.0


def _sort_key(value: Any) -> tuple[int, Any]:
    if isinstance(value, str):
        return (POLICY_ORDER.index(value) if value in POLICY_ORDER else len(POLICY_ORDER), value)
    return (0, value)


def _buckets(
    rows: Sequence[dict[str, Any]], x: str, group: str
) -> dict[Any, list[tuple[Any, np.ndarray]]]:
    """``{group value: [(x value, fractions caught of its games), ...]}``, both sorted."""
    buckets: dict[Any, dict[Any, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        for name in (x, group):
            if row.get(name) is None:
                raise PerimeterDefenseError(
                    f"result rows lack the field {name!r} this figure plots"
                )
        buckets[row.get(group)][row[x]].append(_fraction(row))
    return {
        key: [(v, np.asarray(buckets[key][v])) for v in sorted(buckets[key])]
        for key in sorted(buckets, key=_sort_key)
    }


def curves(
    rows: Sequence[dict[str, Any]], x: str, group: str
) -> dict[Any, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Mean and std (population, as in the tables) of the fraction caught per ``group`` value,
    as functions of ``x``.

    Shapes:
        returns ``{group value: (xs (K,), mean (K,), std (K,))}``, xs sorted.
    """
    return {
        key: (
            np.asarray([v for v, _ in points], dtype=float),
            np.array([f.mean() for _, f in points]),
            np.array([f.std() for _, f in points]),
        )
        for key, points in _buckets(rows, x, group).items()
    }


def mean_intervals(
    rows: Sequence[dict[str, Any]], x: str, group: str, level: float = LEVEL
) -> dict[Any, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Mean fraction caught per ``group`` value and the half-width of its ``level`` confidence
    interval (Student's t over the trials; 0 where one trial was played).

    Shapes:
        returns ``{group value: (xs (K,), mean (K,), half-width (K,))}``, xs sorted.
    """
    out = {}
    for key, points in _buckets(rows, x, group).items():
        half = []
        for _, f in points:
            n = len(f)
            t = scipy_stats.t.ppf(0.5 + level / 2, n - 1) if n > 1 else 0.0
            half.append(t * f.std(ddof=1) / np.sqrt(n) if n > 1 else 0.0)
        out[key] = (
            np.asarray([v for v, _ in points], dtype=float),
            np.array([f.mean() for _, f in points]),
            np.asarray(half),
        )
    return out


def _draw_curves(ax: Axes, data: dict, label, style=None, legend: bool = True) -> None:
    """Means joined by lines, each with a vertical bar of its interval; the curves are moved
    sideways by a few points each, so that bars at one x stay apart while the data keep their
    x values."""
    fig = ax.get_figure()
    assert isinstance(fig, Figure)  # every figure here is built by _figure, without subfigures
    for k, (key, (xs, mean, half)) in enumerate(data.items()):
        kwargs = style(key) if style else {"marker": _MARKERS[k % len(_MARKERS)]}
        shifted = offset_copy(
            ax.transData, fig=fig, x=(k - (len(data) - 1) / 2) * 3.5, y=0.0, units="points"
        )
        line = ax.plot(xs, mean, ms=5, lw=1.4, label=label(key), transform=shifted, **kwargs)[0]
        ax.vlines(
            xs,
            np.clip(mean - half, 0, 1),
            np.clip(mean + half, 0, 1),
            color=line.get_color(),
            lw=1.2,
            transform=shifted,
        )
        ax.update_datalim(np.column_stack([xs, mean]))  # shifted artists do not autoscale
    ax.autoscale_view()
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("fraction of intruders caught")
    ax.grid(alpha=0.3)
    if data and legend:
        ax.legend(fontsize=8)


def _legend_entries(axes: Sequence[Axes]) -> tuple[list[Any], list[str]]:
    """Every curve of ``axes`` once, in order of first appearance."""
    entries: dict[str, Any] = {}
    for ax in axes:
        for handle, text in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(text, handle)
    return list(entries.values()), list(entries)


def _require(rows: Sequence[dict[str, Any]], what: str) -> None:
    if not rows:
        raise PerimeterDefenseError(f"no result rows to plot {what}")


def plot_fraction_by_team_size(rows: Sequence[dict[str, Any]], title: str | None = None) -> Figure:
    """Fraction caught against team size per policy, small and large scales (paper Figure 5)."""
    _require(rows, "the fraction caught by team size")
    small = [r for r in rows if int(r["team_size"]) <= SMALL_SCALE_MAX]
    large = [r for r in rows if int(r["team_size"]) > SMALL_SCALE_MAX]
    scales = [("small scale (N <= 10)", small), ("large scale (N > 10)", large)]
    scales = [(name, part) for name, part in scales if part]
    fig = _figure((5.2 * len(scales), 4.4))
    axes = fig.subplots(1, len(scales), squeeze=False)[0]
    for ax, (name, part) in zip(axes, scales):
        data = mean_intervals(part, "team_size", "policy")
        _draw_curves(ax, data, str, policy_style, legend=False)
        ax.set_xlabel("team size N")
        ax.set_title(name)
    handles, labels = _legend_entries(axes)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(8, len(labels)), fontsize=8)
    fig.suptitle(f"{title}\n{INTERVAL_NOTE}" if title else INTERVAL_NOTE, fontsize=10)
    return fig


@dataclass
class TopView:
    """One panel of a top-view figure: the instant, the dome and what happened before."""

    snapshot: Any
    """A :class:`~perimeter_defense.sim.outcome.Snapshot`."""
    radius: float
    title: str
    events: list = field(default_factory=list)
    """Capture and intrusion markers (:class:`perimeter_defense.plotting.Event`)."""


def plot_top_views(
    panels: Sequence[TopView], ncols: int | None = None, title: str | None = None
) -> Figure:
    """Top views side by side, drawn by :func:`perimeter_defense.plotting.plot_top_view`
    (paper Figure 6 and 7)."""

    if not panels:
        raise PerimeterDefenseError("no games to draw")
    ncols = ncols or len(panels)
    nrows = -(-len(panels) // ncols)
    fig = _figure((4.4 * ncols, 4.2 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    handles: list[Any] = []
    labels: list[str] = []
    for ax, panel in zip(axes, panels):
        plot_top_view(panel.snapshot, panel.radius, title=panel.title, ax=ax, events=panel.events)
        legend = ax.get_legend()
        if legend is not None:  # one legend for the figure, without per-game counts
            if not handles:
                handles = list(legend.legend_handles)
                labels = [re.sub(r" \(\d+\)$", "", t.get_text()) for t in legend.get_texts()]
            legend.remove()
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    if handles:
        fig.legend(
            handles, labels, loc="outside lower center", ncols=min(4, len(handles)), fontsize=8
        )
    if title:
        fig.suptitle(title)
    return fig


def top_view_from_result(result: Any, title: str, at_end: bool = True) -> TopView:
    """The last (or first) recorded instant of game 0 of a played ``GameResult``."""

    if not result.history:
        raise PerimeterDefenseError("the game was played without recording snapshots")
    snap = result.history[-1] if at_end else result.history[0]
    return TopView(snap, result.radius, title, events_from_result(result))


def plot_sample_efficiency(rows: Sequence[dict[str, Any]], title: str | None = None) -> Figure:
    """Fraction caught against team size, one curve per amount of training data (seed
    Figure 8). Rows need a ``demonstrations`` field: the expert-labelled states trained on."""
    _require(rows, "sample efficiency")
    fig = _figure((5.6, 4.0))
    ax = fig.subplots()
    _draw_curves(
        ax,
        mean_intervals(rows, "team_size", "demonstrations"),
        lambda d: f"{d:,} training states" if isinstance(d, (int, float)) else str(d),
    )
    ax.set_xlabel(f"team size N ({INTERVAL_NOTE})")
    ax.set_title(title or "sample efficiency")
    return fig


def plot_fraction_by_radius(rows: Sequence[dict[str, Any]], title: str | None = None) -> Figure:
    """Fraction caught against the dome radius at a fixed team size (paper Figure 9)."""
    _require(rows, "the fraction caught by radius")
    fig = _figure((5.6, 4.0))
    ax = fig.subplots()
    _draw_curves(ax, mean_intervals(rows, "radius", "policy"), str, policy_style)
    ax.set_xlabel(f"perimeter radius R (m) ({INTERVAL_NOTE})")
    sizes = sorted({int(r["team_size"]) for r in rows})
    ax.set_title(title or f"N = {', '.join(map(str, sizes))}")
    return fig


def plot_fraction_by_sensed(rows: Sequence[dict[str, Any]], title: str | None = None) -> Figure:
    """Fraction caught against team size, one curve per number of intruders sensed N_A^f
    (paper Figure 10)."""
    _require(rows, "the fraction caught by intruders sensed")
    fig = _figure((5.6, 4.0))
    ax = fig.subplots()
    data = mean_intervals(rows, "team_size", "n_intruder_features")
    _draw_curves(ax, data, lambda k: f"N_A^f = {k}")
    ax.set_xlabel(f"team size N ({INTERVAL_NOTE})")
    policies = sorted({str(r["policy"]) for r in rows}, key=_sort_key)
    ax.set_title(title or f"{', '.join(policies)}: intruders sensed")
    return fig
