"""An interactive view of a recorded game: one self-contained HTML page (plotly, its JavaScript
inlined) with the dome in 3-D, play/pause buttons and a time slider."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_write_text
from perimeter_defense.plotting.animation import _frame_indices
from perimeter_defense.plotting.events import Event, _event_points, events_from_history
from perimeter_defense.plotting.style import (
    BREACHING_COLOR,
    DEFENDER_COLOR,
    INTRUDER_COLOR,
    PERIMETER_COLOR,
    _check_snapshot,
    _extent,
    _plural,
)
from perimeter_defense.sim.outcome import Snapshot

#: Largest number of frames of the page's animation; longer histories are subsampled.
VIEW_FRAMES = 150

_CSS = {"tab:blue": "#1f77b4", "tab:red": "#d62728", "tab:green": "#2ca02c", "gold": "#ffd700"}


def check_view_path(path: str | os.PathLike) -> None:
    """Refuse a view that cannot be written (suffix, the ``view`` extra) before any work."""
    if Path(path).suffix.lower() != ".html":
        raise PerimeterDefenseError(f"--view expects a .html file; got {os.fspath(path)!r}")
    try:
        import plotly  # noqa: F401
    except ModuleNotFoundError:
        raise PerimeterDefenseError(
            "--view needs the view extra: pip install 'perimeter-defense[view]'"
        ) from None


def _dome_xyz(defenders: np.ndarray, radius: float) -> np.ndarray:
    psi, phi = defenders[..., 0], defenders[..., 1]
    return radius * np.stack(
        [np.cos(phi) * np.cos(psi), np.cos(phi) * np.sin(psi), np.sin(phi)], axis=-1
    )


def _paths(tracks: np.ndarray) -> dict[str, list[Any]]:
    """One line trace for ``(T, K, 3)`` tracks: the agents' paths separated by gaps."""
    xs: list[Any] = []
    ys: list[Any] = []
    zs: list[Any] = []
    for k in range(tracks.shape[1]):
        xs += [*np.round(tracks[:, k, 0], 3), None]
        ys += [*np.round(tracks[:, k, 1], 3), None]
        zs += [*np.round(tracks[:, k, 2], 3), None]
    return {"x": xs, "y": ys, "z": zs}


def save_html_view(
    history: Sequence[Snapshot],
    radius: float,
    path: str | os.PathLike,
    title: str | None = None,
    events: Sequence[Event] | None = None,
    max_frames: int = VIEW_FRAMES,
    fps: int = 10,
) -> None:
    """Write a self-contained page to ``path`` (atomically): the game in 3-D with its paths,
    the agents and events at each instant, play/pause and a slider over time. Needs the
    ``view`` extra (plotly)."""
    check_view_path(path)
    import plotly.graph_objects as go

    if not history:
        raise PerimeterDefenseError("cannot view an empty history; record the game first")
    _check_snapshot(history[0], radius)
    events = list(events) if events is not None else events_from_history(history)
    indices = _frame_indices(len(history), max_frames)
    intruders = np.stack([np.asarray(s.intruders, dtype=float).reshape(-1, 2) for s in history])
    defenders = np.stack([np.asarray(s.defenders, dtype=float).reshape(-1, 2) for s in history])
    path_rows = _frame_indices(len(history), 400)
    d_tracks = _dome_xyz(defenders[path_rows], radius)
    a_tracks = np.concatenate(
        [intruders[path_rows], np.zeros((len(path_rows), intruders.shape[1], 1))], axis=-1
    )
    half = _extent(radius, [intruders.reshape(-1, 2)])

    psi, phi = np.meshgrid(np.linspace(-np.pi, np.pi, 49), np.linspace(0.0, np.pi / 2, 13))
    dome = go.Surface(
        x=radius * np.cos(phi) * np.cos(psi),
        y=radius * np.cos(phi) * np.sin(psi),
        z=radius * np.sin(phi),
        opacity=0.18,
        showscale=False,
        colorscale=[[0, _CSS[PERIMETER_COLOR]], [1, _CSS[PERIMETER_COLOR]]],
        hoverinfo="skip",
        name="Dome",
    )
    circle = np.linspace(0.0, 2 * np.pi, 181)
    line = {"mode": "lines", "hoverinfo": "skip"}
    static = [
        dome,
        go.Scatter3d(
            x=radius * np.cos(circle),
            y=radius * np.sin(circle),
            z=0 * circle,
            line={"color": _CSS[PERIMETER_COLOR], "width": 6},
            name="Perimeter",
            **line,
        ),  # fmt: skip
        go.Scatter3d(
            **_paths(d_tracks),
            line={"color": _CSS[DEFENDER_COLOR], "width": 2},
            opacity=0.5,
            name="Defender path",
            **line,
        ),  # fmt: skip
        go.Scatter3d(
            **_paths(a_tracks),
            line={"color": _CSS[INTRUDER_COLOR], "width": 2},
            opacity=0.5,
            name="Intruder path",
            **line,
        ),  # fmt: skip
    ]

    def moving(snapshot: Snapshot) -> tuple[list[Any], str]:
        d = np.asarray(snapshot.defenders, dtype=float).reshape(-1, 2)
        a = np.asarray(snapshot.intruders, dtype=float).reshape(-1, 2)
        d_alive = np.asarray(snapshot.defender_alive, dtype=bool)
        a_alive = np.asarray(snapshot.intruder_alive, dtype=bool)
        b = np.asarray(snapshot.breaching, dtype=float).reshape(-1)
        has_bp = a_alive & np.isfinite(b)
        xyz = _dome_xyz(d[d_alive], radius)
        captures = _event_points(events, "capture", snapshot.time)
        intrusions = _event_points(events, "intrusion", snapshot.time)
        marker = {"mode": "markers"}
        traces = [
            go.Scatter3d(
                x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], name="Defender",
                marker={"size": 6, "color": _CSS[DEFENDER_COLOR], "line": {"color": "navy"}},
                text=[f"defender {i}" for i in np.flatnonzero(d_alive)], **marker,
            ),
            go.Scatter3d(
                x=a[a_alive, 0], y=a[a_alive, 1], z=np.zeros(int(a_alive.sum())),
                name="Intruder", marker={"size": 5, "color": _CSS[INTRUDER_COLOR]},
                text=[f"intruder {j}" for j in np.flatnonzero(a_alive)], **marker,
            ),
            go.Scatter3d(
                x=radius * np.cos(b[has_bp]), y=radius * np.sin(b[has_bp]),
                z=np.zeros(int(has_bp.sum())), name="Breaching point",
                marker={"size": 4, "color": _CSS[BREACHING_COLOR], "line": {"color": "#b8860b"}},
                **marker,
            ),
            go.Scatter3d(
                x=captures[:, 0], y=captures[:, 1], z=np.zeros(len(captures)),
                name="Capture", marker={"size": 6, "color": "black", "symbol": "x"}, **marker,
            ),
            go.Scatter3d(
                x=intrusions[:, 0], y=intrusions[:, 1], z=np.zeros(len(intrusions)),
                name="Intrusion",
                marker={"size": 7, "color": "darkorange", "symbol": "diamond"}, **marker,
            ),
        ]  # fmt: skip
        heading = (
            f"{title}: " if title else ""
        ) + f"{_plural(len(captures), 'capture')}, {_plural(len(intrusions), 'intrusion')}"
        return traces, f"{heading} (t = {snapshot.time:.2f} s)"

    first, first_title = moving(history[int(indices[0])])
    moving_ids = list(range(len(static), len(static) + len(first)))
    frames = []
    for k in indices:
        traces, heading = moving(history[int(k)])
        frames.append(
            go.Frame(data=traces, traces=moving_ids, name=str(k), layout={"title": heading})
        )
    duration = int(1000 / max(fps, 1))
    play = {"frame": {"duration": duration, "redraw": True}, "fromcurrent": True}
    pause = {"frame": {"duration": 0, "redraw": False}, "mode": "immediate"}
    steps = [
        {
            "method": "animate",
            "label": f"{history[int(k)].time:.2f}",
            "args": [[str(k)], {"frame": {"duration": 0, "redraw": True}, "mode": "immediate"}],
        }
        for k in indices
    ]
    top = max(1.05 * radius, 0.3 * half)
    fig = go.Figure(
        data=[*static, *first],
        frames=frames,
        layout=go.Layout(
            title=first_title,
            scene={
                "xaxis": {"title": "x (m)", "range": [-half, half]},
                "yaxis": {"title": "y (m)", "range": [-half, half]},
                "zaxis": {"title": "z (m)", "range": [0, top]},
                "aspectmode": "manual",
                "aspectratio": {"x": 1, "y": 1, "z": top / (2 * half)},
                "camera": {"eye": {"x": 0.9, "y": -1.3, "z": 0.8}},
            },
            legend={"x": 0.0, "y": 1.0},
            margin={"l": 0, "r": 0, "t": 50, "b": 0},
            updatemenus=[
                {
                    "type": "buttons",
                    "direction": "left",
                    "x": 0.05,
                    "y": 0.02,
                    "xanchor": "left",
                    "yanchor": "bottom",
                    "buttons": [
                        {"label": "Play", "method": "animate", "args": [None, play]},
                        {"label": "Pause", "method": "animate", "args": [[None], pause]},
                    ],
                }
            ],
            sliders=[
                {
                    "active": 0,
                    "x": 0.2,
                    "len": 0.78,
                    "y": 0.02,
                    "yanchor": "bottom",
                    "currentvalue": {"prefix": "t = ", "suffix": " s"},
                    "steps": steps,
                }
            ],
        ),
    )
    html = fig.to_html(include_plotlyjs=True, full_html=True, auto_play=False)
    atomic_write_text(path, html)
