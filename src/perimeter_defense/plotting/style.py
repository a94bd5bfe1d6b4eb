"""Shared look of every picture: colours, figure construction, extents, saving.

Colours follow the paper's figures: perimeter green, defenders blue, intruders red, breaching
points yellow; consumed agents leave a ``Capture`` or ``Intrusion`` marker. Figures are built
on the Agg canvas directly, so nothing goes through pyplot's global state.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_path
from perimeter_defense.sim.outcome import Snapshot

PERIMETER_COLOR = "tab:green"

DEFENDER_COLOR = "tab:blue"

INTRUDER_COLOR = "tab:red"

BREACHING_COLOR = "gold"

CAPTURE_COLOR = "black"

INTRUSION_COLOR = "darkorange"


@dataclass(frozen=True)
class PolicyStyle:
    """How one policy is drawn in every figure: a colour and a marker of its own."""

    color: str
    """A matplotlib colour."""
    marker: str
    """A matplotlib marker."""


#: One colour and marker per registered policy, the same in every figure. The hand-negotiated
#: variant ``NAME+negotiate`` keeps its policy's colour and marker, dashed with a hollow marker.
POLICY_STYLES: dict[str, PolicyStyle] = {
    "expert": PolicyStyle("black", "s"),
    "expert-heading": PolicyStyle("dimgray", "*"),
    "expert-window": PolicyStyle("silver", "8"),
    "gnn": PolicyStyle("tab:blue", "o"),
    "gnn-paper": PolicyStyle("tab:cyan", "D"),
    "mlp": PolicyStyle("tab:red", "^"),
    "mlp-paper": PolicyStyle("tab:pink", "v"),
    "gnn-sampled": PolicyStyle("navy", "3"),
    "mlp-sampled": PolicyStyle("darkred", "4"),
    "greedy": PolicyStyle("tab:orange", "P"),
    "random": PolicyStyle("tab:green", "X"),
    "greedy-wide": PolicyStyle("goldenrod", "p"),
    "random-wide": PolicyStyle("darkgreen", "x"),
    "greedy-azimuth": PolicyStyle("darkorange", "1"),
    "random-azimuth": PolicyStyle("limegreen", "2"),
    "local-matching": PolicyStyle("tab:brown", "d"),
    "component-matching": PolicyStyle("tab:olive", "H"),
    "greedy-matching": PolicyStyle("sienna", ">"),
}

#: Colours and markers for policies outside :data:`POLICY_STYLES`, in order of first use.
_OTHER_STYLES = (
    PolicyStyle("tab:purple", "h"),
    PolicyStyle("tab:brown", "*"),
    PolicyStyle("tab:olive", "p"),
    PolicyStyle("tab:gray", "<"),
)

_NEGOTIATE_SUFFIX = "+negotiate"


def policy_style(name: str) -> dict[str, object]:
    """Keyword arguments of ``Axes.plot`` that draw policy ``name`` as every figure does.

    A name outside :data:`POLICY_STYLES` (a checkpoint registered by the user) gets a colour
    and marker that depend on the name only, so it too looks the same in every figure.
    """
    base = name.removesuffix(_NEGOTIATE_SUFFIX)
    style = POLICY_STYLES.get(base)
    if style is None:
        style = _OTHER_STYLES[sum(base.encode()) % len(_OTHER_STYLES)]
    kwargs: dict[str, object] = {"color": style.color, "marker": style.marker}
    if name.endswith(_NEGOTIATE_SUFFIX):
        kwargs.update(linestyle="--", markerfacecolor="white")
    return kwargs


#: Elevations (degrees) of the dome's contour lines drawn in the top view.
_CONTOUR_ELEVATIONS = (30.0, 60.0)


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _defender_xyz(snapshot: Snapshot, radius: float) -> np.ndarray:
    """``(N, 3)`` where each defender is: the quadrotor's true position when the game flew
    vehicles, else its point on the dome."""
    vehicles = getattr(snapshot, "vehicles", None)
    if vehicles is not None:
        return np.asarray(vehicles, dtype=float).reshape(-1, 3)
    d = np.asarray(snapshot.defenders, dtype=float).reshape(-1, 2)
    return radius * np.stack(
        [np.cos(d[:, 1]) * np.cos(d[:, 0]), np.cos(d[:, 1]) * np.sin(d[:, 0]), np.sin(d[:, 1])],
        axis=-1,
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


def _plural(count: int, word: str) -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> None:
    """Write ``fig`` to ``path`` atomically; the format follows the suffix (PNG by default)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
