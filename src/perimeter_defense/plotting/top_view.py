"""The top view of a game: the dome seen from above, paths, breaching points and events."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from perimeter_defense.plotting.events import Event, _event_points
from perimeter_defense.plotting.style import (
    _CONTOUR_ELEVATIONS,
    BREACHING_COLOR,
    CAPTURE_COLOR,
    DEFENDER_COLOR,
    INTRUDER_COLOR,
    INTRUSION_COLOR,
    PERIMETER_COLOR,
    _check_snapshot,
    _defender_xyz,
    _extent,
    _new_figure,
    _plural,
)
from perimeter_defense.sim.outcome import Snapshot

if TYPE_CHECKING:
    pass


class _TopView:
    """The artists of a top view, created once and updated per instant (fast animation).

    The legend lists only what the instant draws; the clock box sits beside the legend when
    the figure has room for it (``info_outside``), else in the emptiest corner of the axes.
    """

    def __init__(
        self,
        ax: Axes,
        radius: float,
        extent: float,
        title: str | None,
        info_outside: bool = True,
        counts_in_title: bool = False,
    ) -> None:
        self.ax = ax
        self.radius = radius
        self.extent = extent
        self.title = title
        self.info_outside = info_outside
        self.counts_in_title = counts_in_title
        circle = np.linspace(0.0, 2 * np.pi, 361)
        ax.plot(
            radius * np.cos(circle),
            radius * np.sin(circle),
            color=PERIMETER_COLOR,
            lw=2.0,
            zorder=2,
        )
        for elevation in _CONTOUR_ELEVATIONS:
            r = radius * np.cos(np.radians(elevation))
            ax.plot(
                r * np.cos(circle),
                r * np.sin(circle),
                color=PERIMETER_COLOR,
                lw=0.6,
                ls=":",
                alpha=0.7,
                zorder=1,
            )
        faint: dict[str, Any] = {"lw": 0.8, "alpha": 0.35, "zorder": 1}
        dashed: dict[str, Any] = {"lw": 0.8, "ls": "--", "alpha": 0.55, "zorder": 3}
        self.trails_a = LineCollection([], color=INTRUDER_COLOR, **faint)
        self.trails_d = LineCollection([], color=DEFENDER_COLOR, **faint)
        self.heading_a = LineCollection([], color=INTRUDER_COLOR, **dashed)
        self.heading_d = LineCollection([], color=DEFENDER_COLOR, **dashed)
        for lines in (self.trails_a, self.trails_d, self.heading_a, self.heading_d):
            ax.add_collection(lines, autolim=False)
        empty = np.zeros((0, 2))
        # alive agents on top: greedy defenders often idle right where a capture happened
        self.breaching = ax.scatter(
            empty[:, 0],
            empty[:, 1],
            s=46,
            color=BREACHING_COLOR,
            edgecolors="darkgoldenrod",
            linewidths=0.8,
            zorder=5,
        )
        self.defenders = ax.scatter(
            empty[:, 0],
            empty[:, 1],
            s=40,
            color=DEFENDER_COLOR,
            edgecolors="navy",
            linewidths=0.8,
            zorder=6,
        )
        self.intruders = ax.scatter(
            empty[:, 0],
            empty[:, 1],
            s=34,
            color=INTRUDER_COLOR,
            edgecolors="darkred",
            linewidths=0.8,
            zorder=6,
        )
        self.captures = ax.scatter(
            empty[:, 0],
            empty[:, 1],
            s=110,
            marker="X",
            color=CAPTURE_COLOR,
            edgecolors="white",
            linewidths=0.6,
            zorder=4,
        )
        self.intrusions = ax.scatter(
            empty[:, 0],
            empty[:, 1],
            s=110,
            marker="*",
            color=INTRUSION_COLOR,
            edgecolors="black",
            linewidths=0.6,
            zorder=4,
        )
        box = {"boxstyle": "round", "facecolor": "white", "alpha": 0.85, "lw": 0.5}
        if info_outside:  # below the legend, beside the axes: it covers nothing
            self.clock = ax.text(
                1.02, 0.0, "", transform=ax.transAxes, va="bottom", ha="left", fontsize=9,
                bbox=box,
            )  # fmt: skip
        else:
            self.clock = ax.text(
                0.02, 0.98, "", transform=ax.transAxes, va="top", ha="left", fontsize=8,
                zorder=7, bbox=box,
            )  # fmt: skip
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, lw=0.4, alpha=0.4)
        self.legend: Any = None
        self.legend_key: tuple[Any, ...] = ()
        if title:
            ax.set_title(title, fontsize=10)

    def update(
        self, snapshot: Snapshot, events: Sequence[Event], history: Sequence[Snapshot] | None
    ) -> None:
        radius = self.radius
        defenders = np.asarray(snapshot.defenders, dtype=float).reshape(-1, 2)
        intruders = np.asarray(snapshot.intruders, dtype=float).reshape(-1, 2)
        d_alive = np.asarray(snapshot.defender_alive, dtype=bool)
        a_alive = np.asarray(snapshot.intruder_alive, dtype=bool)
        ground_d = _defender_xyz(snapshot, radius)[:, :2]  # true vehicle paths if flown
        breaching = np.asarray(snapshot.breaching, dtype=float).reshape(-1)
        has_bp = a_alive & np.isfinite(breaching)
        bp = radius * np.stack([np.cos(breaching), np.sin(breaching)], axis=-1)

        trails = False
        if history:
            times, tracks_a, tracks_d = self._tracks(history)
            past = int(np.searchsorted(times, snapshot.time + 1e-9, side="right"))
            if past > 1:
                self.trails_a.set_segments(list(tracks_a[:past].swapaxes(0, 1)))
                self.trails_d.set_segments(list(tracks_d[:past].swapaxes(0, 1)))
                trails = True
        heading_a = [np.stack([intruders[j], bp[j]]) for j in np.flatnonzero(has_bp)]
        self.heading_a.set_segments(heading_a)
        targets = np.asarray(snapshot.defender_targets, dtype=int).reshape(-1)
        matched = [
            i
            for i in np.flatnonzero(d_alive & (targets >= 0))
            if targets[i] < len(has_bp) and has_bp[targets[i]]
        ]
        self.heading_d.set_segments([np.stack([ground_d[i], bp[targets[i]]]) for i in matched])

        self.breaching.set_offsets(bp[has_bp])
        self.defenders.set_offsets(ground_d[d_alive])
        # marker area grows with elevation: the top view alone cannot show height
        self.defenders.set_sizes(28.0 + 90.0 * np.sin(defenders[d_alive, 1]))
        self.intruders.set_offsets(intruders[a_alive])
        captures = _event_points(events, "capture", snapshot.time)
        intrusions = _event_points(events, "intrusion", snapshot.time)
        self.captures.set_offsets(captures)
        self.intrusions.set_offsets(intrusions)
        shown = {
            "defender": bool(d_alive.any()),
            "intruder": bool(a_alive.any()),
            "defender path": trails and len(defenders) > 0,
            "intruder path": trails and len(intruders) > 0,
            "breaching": bool(has_bp.any()),
            "heading": bool(heading_a or matched),
        }
        handles = _legend_handles(len(captures), len(intrusions), shown)
        legend_key = tuple(h.get_label() for h in handles)
        if legend_key != self.legend_key:  # rebuilt only when what is drawn changes
            if self.legend is not None:
                self.legend.remove()
            self.legend = self.ax.legend(
                handles=handles,
                loc="upper left",
                bbox_to_anchor=(1.02, 1.0),
                fontsize=9,
                frameon=False,
                borderaxespad=0.0,
            )
            self.legend_key = legend_key
        if self.counts_in_title:
            title = (f"{self.title}: " if self.title else "") + (
                f"{_plural(len(captures), 'capture')}, {_plural(len(intrusions), 'intrusion')}"
            )
            if title != self.ax.get_title():
                self.ax.set_title(title, fontsize=10)
        self.clock.set_text(
            f"t = {snapshot.time:.2f} s\n"
            f"{_plural(int(d_alive.sum()), 'defender')}, "
            f"{_plural(int(a_alive.sum()), 'intruder')} alive"
        )
        if not self.info_outside:
            points = [ground_d[d_alive], intruders[a_alive], bp[has_bp], captures, intrusions]
            self._place_clock(np.concatenate([p.reshape(-1, 2) for p in points]))

    def _tracks(self, history: Sequence[Snapshot]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times and ground tracks of ``history``, stacked once per history (an animation
        draws every frame from the same one)."""
        cached = getattr(self, "_tracks_cache", None)
        if cached is not None and cached[0] is history:
            return cached[1]
        radius = self.radius
        times = np.array([s.time for s in history], dtype=float)
        tracks_a = np.stack([np.asarray(s.intruders, dtype=float).reshape(-1, 2) for s in history])
        tracks_d = np.stack([_defender_xyz(s, radius)[:, :2] for s in history])
        self._tracks_cache = (history, (times, tracks_a, tracks_d))
        return times, tracks_a, tracks_d

    def static_key(self) -> tuple[Any, ...]:
        """What changes the figure apart from :meth:`moving_artists` (legend, title)."""
        return (self.legend_key, self.ax.get_title())

    def moving_artists(self) -> list[Any]:
        """The artists that change every instant (redrawn over a cached background)."""
        return [
            self.trails_a, self.trails_d, self.heading_a, self.heading_d, self.captures,
            self.intrusions, self.breaching, self.defenders, self.intruders, self.clock,
        ]  # fmt: skip

    def _place_clock(self, points: np.ndarray) -> None:
        """Put the clock box in the corner of the axes with the fewest markers under it."""
        e = self.extent
        corners = {  # (x, y, ha, va) in axes fraction, and the region the box may cover
            (0.02, 0.98, "left", "top"): (-e, -0.45 * e, 0.8 * e, e),
            (0.98, 0.98, "right", "top"): (0.45 * e, e, 0.8 * e, e),
            (0.02, 0.02, "left", "bottom"): (-e, -0.45 * e, -e, -0.8 * e),
            (0.98, 0.02, "right", "bottom"): (0.45 * e, e, -e, -0.8 * e),
        }

        def covered(region: tuple[float, float, float, float]) -> int:
            x0, x1, y0, y1 = region
            x, y = points[:, 0], points[:, 1]
            return int(((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)).sum())

        (x, y, ha, va), _ = min(corners.items(), key=lambda item: covered(item[1]))
        self.clock.set_position((x, y))
        clock: Any = self.clock
        clock.set_horizontalalignment(ha)
        clock.set_verticalalignment(va)


def _top_view_extent(
    snapshot: Snapshot, radius: float, events: Sequence[Event], history: Sequence[Snapshot] | None
) -> float:
    intruders = np.asarray(snapshot.intruders, dtype=float).reshape(-1, 2)
    points = [
        intruders[np.asarray(snapshot.intruder_alive, dtype=bool)],
        np.array([[e.x, e.y] for e in events]).reshape(-1, 2),
    ]
    if history:
        points += [
            np.asarray(s.intruders, dtype=float) for s in history if s.time <= snapshot.time + 1e-9
        ]
    return _extent(radius, points)


def _top_view_axes(fig: Figure) -> Axes:
    # fixed margins, not a layout engine: an animation redraws every frame at the same size
    ax = fig.add_axes((0.08, 0.09, 0.62, 0.84))
    ax.set_anchor("W")
    return ax


def plot_top_view(
    snapshot: Snapshot,
    radius: float,
    title: str | None = None,
    ax: Axes | None = None,
    events: Sequence[Event] | None = None,
    history: Sequence[Snapshot] | None = None,
    extent: float | None = None,
) -> Figure:
    """Top view of one instant (the paper's Figures 6-7).

    Draws the perimeter (the dome's base circle, green) with dome contours at 30 and 60
    degrees of elevation, each alive defender (blue) at its ground projection with a marker
    that grows with its elevation, each alive intruder (red) with a dashed line to its
    breaching point on the circle (yellow), a dashed line from each defender to the breaching
    point of its target, and a marker per consumed intruder.

    Args:
        snapshot: the instant to draw.
        radius: dome radius ``R``.
        title: figure title.
        ax: axes to draw into (its figure is returned); default a new figure.
        events: capture and intrusion markers to draw (see :func:`events_from_history` and
            :func:`events_from_result`); events later than ``snapshot.time`` are skipped.
        history: if given, the trajectories up to ``snapshot.time`` are drawn faintly.
        extent: half-width of the square view (m); default fits the dome and the agents.
    """
    _check_snapshot(snapshot, radius)
    events = list(events or ())
    own = ax is None
    if ax is None:
        fig = _new_figure((8.4, 6.0))
        ax = _top_view_axes(fig)
    else:
        fig = ax.get_figure()  # type: ignore[assignment]
    if extent is None:
        extent = _top_view_extent(snapshot, radius, events, history)
    _TopView(ax, radius, extent, title, info_outside=own).update(snapshot, events, history)
    return fig


def _legend_handles(
    n_captures: int, n_intrusions: int, shown: dict[str, bool] | None = None
) -> list[Line2D]:
    """Legend entries of what is drawn (everything when ``shown`` is None); captures and
    intrusions only when there are some."""
    show = shown or {}

    def on(key: str) -> bool:
        return shown is None or show.get(key, False)

    def mark(label: str, **kw: object) -> Line2D:
        return Line2D([], [], ls="none", label=label, **kw)  # type: ignore[arg-type]

    handles = [Line2D([], [], color=PERIMETER_COLOR, lw=2.0, label="Perimeter")]
    if on("defender"):
        handles.append(
            mark("Defender", marker="o", color=DEFENDER_COLOR, markeredgecolor="navy", markersize=8)
        )
    if on("defender path"):
        handles.append(
            Line2D([], [], color=DEFENDER_COLOR, lw=0.8, alpha=0.5, label="Defender path")
        )
    if on("intruder"):
        handles.append(
            mark(
                "Intruder",
                marker="o",
                color=INTRUDER_COLOR,
                markeredgecolor="darkred",
                markersize=6,
            )
        )
    if on("intruder path"):
        handles.append(
            Line2D([], [], color=INTRUDER_COLOR, lw=0.8, alpha=0.5, label="Intruder path")
        )
    if on("breaching"):
        handles.append(
            mark(
                "Breaching point",
                marker="o",
                color=BREACHING_COLOR,
                markeredgecolor="darkgoldenrod",
                markersize=7,
            )
        )
    if on("heading"):
        handles.append(
            Line2D([], [], color="gray", lw=0.8, ls="--", label="Heading to breaching point")
        )
    if shown is None or n_captures:
        handles.append(
            mark(f"Capture ({n_captures})", marker="X", color=CAPTURE_COLOR, markersize=8)
        )
    if shown is None or n_intrusions:
        handles.append(
            mark(
                f"Intrusion ({n_intrusions})",
                marker="*",
                color=INTRUSION_COLOR,
                markeredgecolor="black",
                markersize=11,
            )
        )
    handles.append(
        Line2D([], [], color=PERIMETER_COLOR, lw=0.6, ls=":", label="Dome at 30°, 60° elevation")
    )
    return handles
