"""Pictures of the game: top view, 3-D view and animation, as in the seed's Figures 6-7.

Every function takes data and returns (or writes) a matplotlib :class:`~matplotlib.figure.Figure`
built directly on the Agg canvas, so nothing goes through pyplot's global state and figures
never leak between calls. Colours follow the seed: perimeter green, defenders blue, intruders
red, breaching points yellow; consumed agents leave a ``Capture`` or ``Intrusion`` marker.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .errors import PerimeterDefenseError
from .game import CAPTURED, INTRUDED, GameResult, Snapshot
from .io import atomic_path

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d import Axes3D

PERIMETER_COLOR = "tab:green"
DEFENDER_COLOR = "tab:blue"
INTRUDER_COLOR = "tab:red"
BREACHING_COLOR = "gold"
CAPTURE_COLOR = "black"
INTRUSION_COLOR = "darkorange"

#: Elevations (degrees) of the dome's contour lines drawn in the top view.
_CONTOUR_ELEVATIONS = (30.0, 60.0)
#: Largest number of frames an animation keeps; longer histories are subsampled.
MAX_FRAMES = 200


@dataclass(frozen=True)
class Event:
    """Where and when an intruder was consumed."""

    kind: str
    """``"capture"`` or ``"intrusion"``."""
    intruder: int
    """Index of the intruder."""
    defender: int
    """Index of the capturing defender, ``-1`` for an intrusion."""
    x: float
    """Ground x of the intruder when it was consumed (m)."""
    y: float
    """Ground y of the intruder when it was consumed (m)."""
    time: float | None
    """Time of the event (s), to the recording interval; ``None`` when unknown."""


# ----------------------------------------------------------------------------------------
# events


def events_from_result(result: GameResult, game: int = 0) -> list[Event]:
    """Capture and intrusion events of one game of a :class:`GameResult`, exactly.

    Positions are the final ones (consumed agents stay where they were consumed); times are
    taken from ``result.history`` when it was recorded for this game, else ``None``.
    """
    if not 0 <= game < len(result.captures):
        raise PerimeterDefenseError(f"game {game} is not in a batch of {len(result.captures)}")
    times: dict[int, float] = {}
    if game == 0 and result.history:
        times = {
            e.intruder: e.time for e in events_from_history(result.history) if e.time is not None
        }
    events = []
    for j, outcome in enumerate(result.outcome[game]):
        if outcome not in (CAPTURED, INTRUDED):
            continue
        x, y = (float(v) for v in result.intruders[game, j])
        captured = outcome == CAPTURED
        events.append(
            Event(
                "capture" if captured else "intrusion",
                j,
                int(result.captured_by[game, j]) if captured else -1,
                x,
                y,
                times.get(j),
            )
        )
    return events


def events_from_history(history: Sequence[Snapshot]) -> list[Event]:
    """Capture and intrusion events reconstructed from recorded snapshots.

    An intruder is consumed between the last snapshot where it is alive and the next one. It
    was captured if a defender disappeared in the same interval (captures consume both agents;
    intrusions only the intruder), else it intruded. When several agents disappear in one
    interval, defenders and intruders are paired nearest azimuth first: a capture happens on
    the dome's base, where a defender and an intruder within ``eps`` share their azimuth.
    The position is the intruder's first recorded position after it disappeared, the event
    time the time of that snapshot.
    """
    if len(history) < 2:
        return []
    intruder_alive = np.stack([np.asarray(s.intruder_alive, dtype=bool) for s in history])
    defender_alive = np.stack([np.asarray(s.defender_alive, dtype=bool) for s in history])
    events: list[Event] = []
    for k in range(1, len(history)):
        gone_a = np.flatnonzero(intruder_alive[k - 1] & ~intruder_alive[k])
        if gone_a.size == 0:
            continue
        gone_d = list(np.flatnonzero(defender_alive[k - 1] & ~defender_alive[k]))
        snap = history[k]
        positions = np.asarray(snap.intruders, dtype=float)[gone_a]
        if not np.isfinite(positions).all():
            positions = np.where(
                np.isfinite(positions),
                positions,
                np.asarray(history[k - 1].intruders, dtype=float)[gone_a],
            )
        azimuth_a = np.arctan2(positions[:, 1], positions[:, 0])
        azimuth_d = np.asarray(snap.defenders, dtype=float)[gone_d, 0] if gone_d else np.zeros(0)
        captor = {int(j): -1 for j in gone_a}
        if gone_d:
            gap = np.abs(np.angle(np.exp(1j * (azimuth_a[:, None] - azimuth_d[None, :]))))
            order = np.argsort(gap, axis=None, kind="stable")
            used_a: set[int] = set()
            used_d: set[int] = set()
            for flat in order:
                a, d = divmod(int(flat), len(gone_d))
                if a not in used_a and d not in used_d:
                    used_a.add(a)
                    used_d.add(d)
                    captor[int(gone_a[a])] = int(gone_d[d])
        for a, j in enumerate(gone_a):
            d = captor[int(j)]
            events.append(
                Event(
                    "capture" if d >= 0 else "intrusion",
                    int(j),
                    d,
                    float(positions[a, 0]),
                    float(positions[a, 1]),
                    float(snap.time),
                )
            )
    return events


# ----------------------------------------------------------------------------------------
# top view


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _ground_projection(defenders: np.ndarray, radius: float) -> np.ndarray:
    """``(N, 2)`` ground point below each defender."""
    defenders = np.asarray(defenders, dtype=float).reshape(-1, 2)
    horizontal = radius * np.cos(defenders[:, 1])
    return np.stack(
        [horizontal * np.cos(defenders[:, 0]), horizontal * np.sin(defenders[:, 0])], axis=-1
    )


def _extent(radius: float, points: Sequence[np.ndarray]) -> float:
    """Half-width of a square view holding the dome and every finite point, with a margin."""
    reach = 1.25 * radius
    for p in points:
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        p = p[np.isfinite(p).all(axis=1)]
        if p.size:
            reach = max(reach, 1.06 * float(np.abs(p).max()))
    return reach


def _check_snapshot(snapshot: Snapshot, radius: float) -> None:
    if not np.isfinite(radius) or radius <= 0:
        raise PerimeterDefenseError(f"radius must be a positive finite number; got {radius!r}")
    if np.asarray(snapshot.defenders).reshape(-1, 2).shape[0] != len(snapshot.defender_alive):
        raise PerimeterDefenseError("snapshot defenders and defender_alive disagree in length")
    if np.asarray(snapshot.intruders).reshape(-1, 2).shape[0] != len(snapshot.intruder_alive):
        raise PerimeterDefenseError("snapshot intruders and intruder_alive disagree in length")


def _event_points(events: Sequence[Event], kind: str, time: float) -> np.ndarray:
    """``(K, 2)`` positions of the events of ``kind`` that happened by ``time``."""
    return np.array(
        [
            [e.x, e.y]
            for e in events
            if e.kind == kind and (e.time is None or e.time <= time + 1e-9)
        ],
        dtype=float,
    ).reshape(-1, 2)


def _plural(count: int, word: str) -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


class _TopView:
    """The artists of a top view, created once and updated per instant (fast animation)."""

    def __init__(self, ax: Axes, radius: float, extent: float, title: str | None) -> None:
        self.ax = ax
        self.radius = radius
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
        faint: dict[str, Any] = {"lw": 0.7, "alpha": 0.3, "zorder": 1}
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
        self.clock = ax.text(
            0.02,
            0.98,
            "",
            transform=ax.transAxes,
            va="top",
            ha="left",
            fontsize=8,
            zorder=3.5,  # under the agents and markers: in small panels it may overlap them
            bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.6, "lw": 0.5},
        )
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, lw=0.4, alpha=0.4)
        self.legend = ax.legend(
            handles=_legend_handles(0, 0),
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            fontsize=9,
            frameon=False,
            borderaxespad=0.0,
        )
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
        ground_d = _ground_projection(defenders, radius)
        breaching = np.asarray(snapshot.breaching, dtype=float).reshape(-1)
        has_bp = a_alive & np.isfinite(breaching)
        bp = radius * np.stack([np.cos(breaching), np.sin(breaching)], axis=-1)

        if history:
            past = [s for s in history if s.time <= snapshot.time + 1e-9]
            tracks_a = [np.asarray(s.intruders, dtype=float).reshape(-1, 2) for s in past]
            tracks_d = [_ground_projection(s.defenders, radius) for s in past]
            if len(past) > 1:
                self.trails_a.set_segments(list(np.stack(tracks_a, axis=1)))
                self.trails_d.set_segments(list(np.stack(tracks_d, axis=1)))
        self.heading_a.set_segments(
            [np.stack([intruders[j], bp[j]]) for j in np.flatnonzero(has_bp)]
        )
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
        texts = self.legend.get_texts()
        texts[4].set_text(f"Capture ({len(captures)})")
        texts[5].set_text(f"Intrusion ({len(intrusions)})")
        self.clock.set_text(
            f"t = {snapshot.time:.2f} s\n"
            f"{_plural(int(d_alive.sum()), 'defender')}, "
            f"{_plural(int(a_alive.sum()), 'intruder')} alive"
        )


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
    """Top view of one instant (the seed's Figures 6-7).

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
    if ax is None:
        fig = _new_figure((8.4, 6.0))
        ax = _top_view_axes(fig)
    else:
        fig = ax.get_figure()  # type: ignore[assignment]
    if extent is None:
        extent = _top_view_extent(snapshot, radius, events, history)
    _TopView(ax, radius, extent, title).update(snapshot, events, history)
    return fig


def _legend_handles(n_captures: int, n_intrusions: int) -> list[Line2D]:
    def mark(label: str, **kw: object) -> Line2D:
        return Line2D([], [], ls="none", label=label, **kw)  # type: ignore[arg-type]

    return [
        Line2D([], [], color=PERIMETER_COLOR, lw=2.0, label="Perimeter"),
        mark("Defender", marker="o", color=DEFENDER_COLOR, markeredgecolor="navy", markersize=8),
        mark("Intruder", marker="o", color=INTRUDER_COLOR, markeredgecolor="darkred", markersize=6),
        mark(
            "Breaching point",
            marker="o",
            color=BREACHING_COLOR,
            markeredgecolor="darkgoldenrod",
            markersize=7,
        ),
        mark(f"Capture ({n_captures})", marker="X", color=CAPTURE_COLOR, markersize=8),
        mark(
            f"Intrusion ({n_intrusions})",
            marker="*",
            color=INTRUSION_COLOR,
            markeredgecolor="black",
            markersize=11,
        ),
        Line2D([], [], color="gray", lw=0.8, ls="--", label="Heading to breaching point"),
        Line2D([], [], color=PERIMETER_COLOR, lw=0.6, ls=":", label="Dome at 30°, 60° elevation"),
    ]


# ----------------------------------------------------------------------------------------
# 3-D view


def plot_3d_view(
    snapshot: Snapshot,
    radius: float,
    title: str | None = None,
    events: Sequence[Event] | None = None,
) -> Figure:
    """3-D view of one instant: the dome as a wireframe, defenders on it, intruders on the ground.

    Args:
        snapshot: the instant to draw.
        radius: dome radius ``R``.
        title: figure title.
        events: capture and intrusion markers, drawn on the ground.
    """
    _check_snapshot(snapshot, radius)
    events = list(events or ())
    fig = _new_figure((8.0, 6.4))
    ax = cast("Axes3D", fig.add_axes((0.0, 0.0, 1.0, 0.92), projection="3d"))
    defenders = np.asarray(snapshot.defenders, dtype=float).reshape(-1, 2)
    intruders = np.asarray(snapshot.intruders, dtype=float).reshape(-1, 2)
    d_alive = np.asarray(snapshot.defender_alive, dtype=bool)
    a_alive = np.asarray(snapshot.intruder_alive, dtype=bool)
    breaching = np.asarray(snapshot.breaching, dtype=float).reshape(-1)

    azimuth, elevation = np.meshgrid(
        np.linspace(-np.pi, np.pi, 37), np.linspace(0.0, np.pi / 2, 10)
    )
    ax.plot_wireframe(
        radius * np.cos(elevation) * np.cos(azimuth),
        radius * np.cos(elevation) * np.sin(azimuth),
        radius * np.sin(elevation),
        color=PERIMETER_COLOR,
        lw=0.4,
        alpha=0.45,
    )
    circle = np.linspace(0.0, 2 * np.pi, 361)
    ax.plot(radius * np.cos(circle), radius * np.sin(circle), 0.0, color=PERIMETER_COLOR, lw=2.0)

    xyz = radius * np.stack(
        [
            np.cos(defenders[:, 1]) * np.cos(defenders[:, 0]),
            np.cos(defenders[:, 1]) * np.sin(defenders[:, 0]),
            np.sin(defenders[:, 1]),
        ],
        axis=-1,
    )
    has_bp = a_alive & np.isfinite(breaching)
    bp = radius * np.stack([np.cos(breaching), np.sin(breaching)], axis=-1)
    for j in np.flatnonzero(has_bp):
        ax.plot(
            [intruders[j, 0], bp[j, 0]],
            [intruders[j, 1], bp[j, 1]],
            [0.0, 0.0],
            color=INTRUDER_COLOR,
            lw=0.8,
            ls="--",
            alpha=0.55,
        )
    flat: dict[str, Any] = {"depthshade": False, "linewidths": 0.8}
    ax.scatter(
        bp[has_bp, 0],
        bp[has_bp, 1],
        0.0,
        s=40,
        color=BREACHING_COLOR,
        edgecolors="darkgoldenrod",
        **flat,
    )
    ax.scatter(
        xyz[d_alive, 0],
        xyz[d_alive, 1],
        xyz[d_alive, 2],
        s=44,
        color=DEFENDER_COLOR,
        edgecolors="navy",
        **flat,
    )
    ax.scatter(
        intruders[a_alive, 0],
        intruders[a_alive, 1],
        0.0,
        s=30,
        color=INTRUDER_COLOR,
        edgecolors="darkred",
        **flat,
    )
    captures = _event_points(events, "capture", snapshot.time)
    intrusions = _event_points(events, "intrusion", snapshot.time)
    ax.scatter(
        captures[:, 0],
        captures[:, 1],
        0.0,
        s=60,
        marker="X",
        color=CAPTURE_COLOR,
        edgecolors="white",
        **flat,
    )
    ax.scatter(
        intrusions[:, 0],
        intrusions[:, 1],
        0.0,
        s=90,
        marker="*",
        color=INTRUSION_COLOR,
        edgecolors="black",
        **flat,
    )

    half = _extent(radius, [intruders[a_alive], captures, intrusions])
    top = max(1.05 * radius, 0.3 * half)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_zlim(0.0, top)
    ax.set_box_aspect((1.0, 1.0, top / (2 * half)))
    ax.set_zticks([0.0, radius], labels=["0", f"{radius:.3g}"])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=28, azim=-60)
    ax.legend(
        handles=_legend_handles(len(captures), len(intrusions))[:6],
        loc="upper left",
        bbox_to_anchor=(0.0, 1.0),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle((title + "\n" if title else "") + f"t = {snapshot.time:.2f} s", fontsize=10)
    return fig


# ----------------------------------------------------------------------------------------
# files


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> None:
    """Write ``fig`` to ``path`` atomically; the format follows the suffix (PNG by default)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)


def _frame_indices(length: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` evenly spaced indices into ``length`` items, the last included."""
    if length <= max_frames:
        return np.arange(length)
    return np.unique(np.round(np.linspace(0, length - 1, max_frames)).astype(int))


def save_animation(
    history: Sequence[Snapshot],
    radius: float,
    path: str | os.PathLike,
    title: str | None = None,
    fps: int = 10,
    max_frames: int = MAX_FRAMES,
    dpi: int = 72,
    trails: bool = True,
) -> None:
    """Write the game as a GIF of top views, atomically.

    The view is fixed over the whole game; capture and intrusion markers appear as they
    happen, and each frame shows its elapsed time. Histories longer than ``max_frames``
    snapshots are subsampled evenly (the first and last snapshots are always kept).

    Args:
        history: recorded snapshots (``play(..., record=True).history``).
        radius: dome radius ``R``.
        path: output ``.gif`` file.
        title: title shown above every frame.
        fps: frames per second of the GIF.
        max_frames: largest number of frames.
        dpi: resolution of the frames.
        trails: draw each agent's path so far.
    """
    from matplotlib.animation import PillowWriter

    if not history:
        raise PerimeterDefenseError("cannot animate an empty history; record the game first")
    if fps < 1 or max_frames < 1:
        raise PerimeterDefenseError(f"fps and max_frames must be >= 1; got {fps}, {max_frames}")
    _check_snapshot(history[0], radius)
    events = events_from_history(history)
    extent = _extent(radius, [np.asarray(s.intruders, dtype=float) for s in history])
    fig = _new_figure((8.4, 6.0))
    view = _TopView(_top_view_axes(fig), radius, extent, title)

    class _GifWriter(PillowWriter):
        # PillowWriter picks the format from the suffix; the temporary file has none
        def finish(self) -> None:
            frames = self._frames  # type: ignore[attr-defined]
            frames[0].save(
                self.outfile,
                format="GIF",
                save_all=True,
                append_images=frames[1:],
                duration=int(1000 / self.fps),
                loop=0,
            )

    # one render per frame: artists are updated in place rather than redrawn from scratch
    writer = _GifWriter(fps=fps)
    with atomic_path(path) as tmp, writer.saving(fig, str(tmp), dpi):
        for k in _frame_indices(len(history), max_frames):
            view.update(history[k], events, history[: k + 1] if trails else None)
            writer.grab_frame()
