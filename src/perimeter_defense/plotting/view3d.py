"""The 3-D view of a game: the dome, the defenders on it and the intruders on the ground."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from matplotlib.figure import Figure

from perimeter_defense.plotting.events import Event, _event_points
from perimeter_defense.plotting.style import (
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
)
from perimeter_defense.plotting.top_view import _legend_handles
from perimeter_defense.sim.outcome import Snapshot

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d import Axes3D


def plot_3d_view(
    snapshot: Snapshot,
    radius: float,
    title: str | None = None,
    events: Sequence[Event] | None = None,
    history: Sequence[Snapshot] | None = None,
) -> Figure:
    """3-D view of one instant: the dome as a wireframe, defenders on it, intruders on the ground.

    Args:
        snapshot: the instant to draw.
        radius: dome radius ``R``.
        title: figure title.
        events: capture and intrusion markers, drawn on the ground.
        history: if given, the paths up to ``snapshot.time``: defenders' on the dome,
            intruders' on the ground.
    """
    _check_snapshot(snapshot, radius)
    events = list(events or ())
    fig = _new_figure((8.0, 6.4))
    ax = cast("Axes3D", fig.add_axes((0.0, 0.0, 1.0, 0.92), projection="3d"))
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

    xyz = _defender_xyz(snapshot, radius)  # a quadrotor's true position when vehicles flew
    past = [s for s in history or () if s.time <= snapshot.time + 1e-9]
    trails = len(past) > 1
    if trails:
        tracks_a = np.stack([np.asarray(s.intruders, dtype=float).reshape(-1, 2) for s in past])
        tracks_d = np.stack([_defender_xyz(s, radius) for s in past])
        path: dict[str, Any] = {"lw": 0.8, "alpha": 0.45}
        for a in range(tracks_a.shape[1]):
            ax.plot(tracks_a[:, a, 0], tracks_a[:, a, 1], 0.0, color=INTRUDER_COLOR, **path)
        for d in range(tracks_d.shape[1]):
            track = tracks_d[:, d]
            ax.plot(track[:, 0], track[:, 1], track[:, 2], color=DEFENDER_COLOR, **path)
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

    half = _extent(radius, [intruders[a_alive], captures, intrusions, *(s.intruders for s in past)])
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
        handles=[
            h
            for h in _legend_handles(
                len(captures),
                len(intrusions),
                {
                    "defender": bool(d_alive.any()),
                    "intruder": bool(a_alive.any()),
                    "defender path": trails,
                    "intruder path": trails,
                    "breaching": bool(has_bp.any()),
                    "heading": bool(has_bp.any()),
                },
            )
            if not str(h.get_label()).startswith("Dome at")
        ],
        loc="upper left",
        bbox_to_anchor=(0.0, 1.0),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle((title + "\n" if title else "") + f"t = {snapshot.time:.2f} s", fontsize=10)
    return fig
