"""Captures and intrusions of a game as events with a time and a place, for drawing."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED, GameResult, Snapshot
from perimeter_defense.sim.trajectory import Trajectory

if TYPE_CHECKING:
    pass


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


def events_from_trajectory(trajectory: Trajectory, game: int = 0) -> list[Event]:
    """The exact events of recorded game ``game`` of a
    :class:`~perimeter_defense.sim.trajectory.Trajectory` (index into its ``games``)."""
    ev = trajectory.events
    if not 0 <= game < len(trajectory.games):
        raise PerimeterDefenseError(
            f"game {game} is not in a trajectory of {len(trajectory.games)} recorded game(s)"
        )
    if not len(ev.get("game", ())):
        return []
    keep = np.flatnonzero(ev["game"] == trajectory.games[game])
    return [
        Event(
            "capture" if int(ev["kind"][k]) == 0 else "intrusion",
            int(ev["intruder"][k]),
            int(ev["defender"][k]),
            float(ev["x"][k]),
            float(ev["y"][k]),
            float(ev["time"][k]),
        )
        for k in keep
    ]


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
