"""Trajectories: every step of a batch of games, recorded from outside the game, saved and loaded.

A :class:`Recorder` attaches to a :class:`~perimeter_defense.sim.game.Game` and keeps the state
of the chosen games before every step, the targets and breaching points that step used, and
the final state. :meth:`Trajectory.save` writes an ``.npz`` (and optionally a long ``.csv``);
:func:`load_trajectory` reads the ``.npz`` back, and :meth:`Trajectory.snapshots` turns one game
into the :class:`~perimeter_defense.sim.outcome.Snapshot` list the pictures draw.

The ``.npz`` schema (``G`` games recorded, ``T`` instants, ``N`` defenders, ``M`` intruders;
instants after a game's end repeat its final state, ``length`` counts each game's own):

========================  ==============  ===================================================
key                       shape, dtype    meaning
========================  ==============  ===================================================
``time``                  (G, T) float    time of each instant (s)
``length``                (G,) int        instants of each game (``steps + 1``)
``games``                 (G,) int        index of each recorded game in the batch
``defenders``             (G, T, N, 2)    azimuth, elevation on the dome (rad)
``defenders_xyz``         (G, T, N, 3)    the same in metres
``intruders``             (G, T, M, 2)    ground x, y (m)
``defender_alive``        (G, T, N) bool  alive flags
``intruder_alive``        (G, T, M) bool
``targets``               (G, T, N) int   target intruder of the step from this instant, -1 none
``breaching``             (G, T, M)       azimuth of each intruder's breaching point (NaN none)
``defender_breaching``    (G, T, N)       azimuth each defender heads for (NaN when holding)
``event_game`` ...        (E,)            ``event_game``, ``event_kind`` (0 capture, 1
                                          intrusion), ``event_time``, ``event_step``,
                                          ``event_intruder``, ``event_defender`` (-1 for an
                                          intrusion), ``event_x``, ``event_y``
``radius``, ``dt``        ()              dome radius (m), time step (s)
``meta``                  () str          JSON: policy, seed, team sizes, rules
========================  ==============  ===================================================
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_path
from perimeter_defense.reading import DuplicateKeyError, read_npz, shorten, unique_keys
from perimeter_defense.sim.bounds import MAX_AGENTS
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import dome_to_cartesian
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED, GameResult, Snapshot
from perimeter_defense.sim.scenarios import MAX_RADIUS

#: Arrays of a trajectory file, each with a leading games axis.
_PER_GAME = (
    "time",
    "defenders",
    "intruders",
    "defender_alive",
    "intruder_alive",
    "targets",
    "breaching",
    "defender_breaching",
)
EVENT_KINDS = ("capture", "intrusion")


@dataclass
class Trajectory:
    """Every recorded instant of some games of a batch (see the module's schema)."""

    time: np.ndarray
    length: np.ndarray
    games: np.ndarray
    defenders: np.ndarray
    intruders: np.ndarray
    defender_alive: np.ndarray
    intruder_alive: np.ndarray
    targets: np.ndarray
    breaching: np.ndarray
    defender_breaching: np.ndarray
    events: dict[str, np.ndarray]
    radius: float
    dt: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def defenders_xyz(self) -> np.ndarray:
        """``(G, T, N, 3)`` defender positions in metres."""
        return dome_to_cartesian(self.defenders, self.radius)

    def snapshots(self, game: int = 0) -> list[Snapshot]:
        """The instants of recorded game ``game`` (an index into :attr:`games`)."""
        if not 0 <= game < len(self.games):
            raise PerimeterDefenseError(
                f"game {game} is not in a trajectory of {len(self.games)} recorded game(s)"
            )
        return [
            Snapshot(
                float(self.time[game, t]),
                self.defenders[game, t],
                self.intruders[game, t],
                self.defender_alive[game, t],
                self.intruder_alive[game, t],
                self.breaching[game, t],
                self.targets[game, t],
            )
            for t in range(int(self.length[game]))
        ]

    def save(self, path: str | os.PathLike) -> None:
        """Write the ``.npz`` (or, for a ``.csv`` path, one row per agent and instant)."""
        if Path(path).suffix.lower() == ".csv":
            self.save_csv(path)
            return
        arrays = {name: getattr(self, name) for name in _PER_GAME}
        arrays.update(
            length=self.length,
            games=self.games,
            defenders_xyz=self.defenders_xyz,
            radius=np.float64(self.radius),
            dt=np.float64(self.dt),
            meta=np.array(json.dumps(self.meta)),
            **{f"event_{k}": v for k, v in self.events.items()},
        )
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    def save_csv(self, path: str | os.PathLike) -> None:
        """One row per game, instant and agent: positions in metres and angles, flags."""
        xyz = self.defenders_xyz
        decimals = time_decimals(self.dt)
        with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
            out = csv.writer(f)
            out.writerow(
                [
                    "game",
                    "step",
                    "time",
                    "agent",
                    "index",
                    "x",
                    "y",
                    "z",
                    "azimuth",
                    "elevation",
                    "alive",
                    "target",
                    "breaching",
                ]  # fmt: skip
            )
            for g, game in enumerate(self.games):
                for t in range(int(self.length[g])):
                    now = round(float(self.time[g, t]), decimals)
                    for i in range(self.defenders.shape[2]):
                        out.writerow(
                            [
                                int(game),
                                t,
                                now,
                                "defender",
                                i,
                                *(f"{v:.6f}" for v in xyz[g, t, i]),
                                *(f"{v:.6f}" for v in self.defenders[g, t, i]),
                                int(self.defender_alive[g, t, i]),
                                int(self.targets[g, t, i]),
                                _angle(self.defender_breaching[g, t, i]),
                            ]  # fmt: skip
                        )
                    for j in range(self.intruders.shape[2]):
                        x, y = self.intruders[g, t, j]
                        out.writerow(
                            [
                                int(game),
                                t,
                                now,
                                "intruder",
                                j,
                                f"{x:.6f}",
                                f"{y:.6f}",
                                "0",
                                f"{np.arctan2(y, x):.6f}",
                                "0",
                                int(self.intruder_alive[g, t, j]),
                                "",
                                _angle(self.breaching[g, t, j]),
                            ]  # fmt: skip
                        )


def _angle(value: float) -> str:
    return f"{value:.6f}" if np.isfinite(value) else ""


def time_decimals(dt: float) -> int:
    """Decimal places that show every multiple of ``dt`` exactly (0.01 -> 2)."""
    for k in range(12):
        if abs(round(dt, k) - dt) < 1e-12:
            return k
    return 12


#: Largest trajectory file read, and most bytes its arrays may hold once decompressed.
MAX_TRAJECTORY_BYTES = 256 << 20
#: dtype kinds of each array of a trajectory file (``f`` float, ``i`` integer, ``b`` bool).
_KINDS = {
    "time": "f",
    "length": "iu",
    "games": "iu",
    "defenders": "f",
    "intruders": "f",
    "defender_alive": "b",
    "intruder_alive": "b",
    "targets": "iu",
    "breaching": "f",
    "defender_breaching": "f",
    "radius": "fiu",
    "dt": "fiu",
}
_EVENT_KINDS = {
    "game": "iu",
    "kind": "iu",
    "time": "f",
    "step": "iu",
    "intruder": "iu",
    "defender": "iu",
    "x": "f",
    "y": "f",
}
#: Types of the ``meta`` fields this package writes.
_META_TYPES: dict[str, tuple[type, ...]] = {
    "policy": (str,),
    "seed": (int,),
    "defenders": (int,),
    "intruders": (int,),
    "rules": (dict,),
}


def load_trajectory(path: str | os.PathLike) -> Trajectory:
    """Read a trajectory ``.npz`` written by :meth:`Trajectory.save`, checked throughout.

    The file is read as a regular file of at most :data:`MAX_TRAJECTORY_BYTES`, whose arrays
    hold at most as many bytes once decompressed (checked from the headers before any is
    allocated), without pickles.

    Raises:
        PerimeterDefenseError: any bound above, or a file that is not a well-formed
            trajectory (keys, dtypes, shapes, lengths, finite positions and times, a JSON
            ``meta`` object), in one line naming the file.
    """
    where = f"trajectory file {str(path)!r}"
    if Path(path).suffix.lower() != ".npz":
        raise PerimeterDefenseError(f"a trajectory is read from its .npz file; got {str(path)!r}")
    arrays = read_npz(path, "trajectory file", MAX_TRAJECTORY_BYTES, MAX_TRAJECTORY_BYTES)
    events = _check_arrays(arrays, where)
    return Trajectory(
        **{k: arrays[k] for k in _PER_GAME},
        length=arrays["length"].astype(np.int64),
        games=arrays["games"].astype(np.int64),
        events=events,
        radius=float(arrays["radius"]),
        dt=float(arrays["dt"]),
        meta=_meta(arrays.get("meta"), where),
    )


def _check_arrays(arrays: dict[str, np.ndarray], where: str) -> dict[str, np.ndarray]:
    """Raise unless ``arrays`` form a trajectory; returns its events."""
    for key, kinds in _KINDS.items():
        if key not in arrays:
            raise PerimeterDefenseError(f"{where} is not a trajectory file: no {key!r}")
        if arrays[key].dtype.kind not in kinds:
            raise PerimeterDefenseError(
                f"{where}: {key!r} must hold {_KIND_NAMES[kinds[0]]}s; got {arrays[key].dtype}"
            )
    for key in ("radius", "dt"):
        value = arrays[key]
        if value.shape != () or not np.isfinite(value) or value <= 0:
            raise PerimeterDefenseError(
                f"{where}: {key!r} must be one positive finite number; got {_shown(value)}"
            )
    if arrays["radius"] > MAX_RADIUS:  # the bound of a scenario file's radius
        raise PerimeterDefenseError(
            f"{where}: 'radius' must be at most {MAX_RADIUS:g} m; got {_shown(arrays['radius'])}"
        )
    time = arrays["time"]
    if time.ndim != 2 or min(time.shape) < 1:
        raise PerimeterDefenseError(
            f"{where}: 'time' must have shape (games, instants), both at least 1; got {time.shape}"
        )
    g, t = time.shape
    n = arrays["defenders"].shape[2] if arrays["defenders"].ndim == 4 else -1
    m = arrays["intruders"].shape[2] if arrays["intruders"].ndim == 4 else -1
    for side, count in (("defenders", n), ("intruders", m)):
        if count > MAX_AGENTS:  # zeros compress well: a small file can name a million agents
            raise PerimeterDefenseError(
                f"{where} holds {count:,} {side} per game, over the limit of {MAX_AGENTS:,}"
                " that a game may have"
            )
    shapes = {
        "length": (g,),
        "games": (g,),
        "defenders": (g, t, n, 2),
        "intruders": (g, t, m, 2),
        "defender_alive": (g, t, n),
        "intruder_alive": (g, t, m),
        "targets": (g, t, n),
        "breaching": (g, t, m),
        "defender_breaching": (g, t, n),
    }
    for key, shape in shapes.items():
        if arrays[key].shape != shape or min(shape) < 0:
            raise PerimeterDefenseError(
                f"{where}: {key!r} has shape {arrays[key].shape}; the file's other arrays"
                f" give {shape}"
            )
    length = arrays["length"]
    if ((length < 1) | (length > t)).any():
        raise PerimeterDefenseError(
            f"{where}: every game's 'length' must lie in [1, {t}]; got"
            f" {int(length[(length < 1) | (length > t)][0])}"
        )
    for key in ("time", "defenders", "intruders"):
        _finite(arrays[key], key, where)
    xyz = arrays.get("defenders_xyz")
    if xyz is not None:  # rebuilt from the angles on reading, but a file is read by others too
        if xyz.shape != (g, t, n, 3) or xyz.dtype.kind != "f":
            raise PerimeterDefenseError(
                f"{where}: 'defenders_xyz' is {xyz.dtype}{list(xyz.shape)}; the file's other"
                f" arrays give numbers of shape {[g, t, n, 3]}"
            )
        _finite(xyz, "defenders_xyz", where)
    for key in ("breaching", "defender_breaching"):  # NaN: no breaching point
        if np.isinf(arrays[key]).any():
            raise PerimeterDefenseError(f"{where}: {key!r} holds an infinity")
    targets = arrays["targets"]
    if ((targets < -1) | (targets >= m)).any():
        raise PerimeterDefenseError(f"{where}: 'targets' must lie in [-1, {m}) (-1: none)")
    return _check_events(arrays, where, t, n, m)


_KIND_NAMES = {"f": "number", "i": "integer", "b": "boolean", "u": "integer"}


def _check_events(
    arrays: dict[str, np.ndarray], where: str, t: int, n: int, m: int
) -> dict[str, np.ndarray]:
    events = {k[len("event_") :]: v for k, v in arrays.items() if k.startswith("event_")}
    if not events:
        return {}
    missing = [k for k in _EVENT_KINDS if k not in events]
    if missing or set(events) - set(_EVENT_KINDS):
        name = missing[0] if missing else sorted(set(events) - set(_EVENT_KINDS))[0]
        raise PerimeterDefenseError(f"{where}: the events lack or add 'event_{shorten(name)}'")
    count = events["game"].shape
    for key, kinds in _EVENT_KINDS.items():
        value = events[key]
        if value.dtype.kind not in kinds or value.shape != count or value.ndim != 1:
            raise PerimeterDefenseError(
                f"{where}: 'event_{key}' must be {count[0] if len(count) == 1 else 'E'}"
                f" {_KIND_NAMES[kinds[0]]}s; got {value.dtype} of shape {value.shape}"
            )
        if kinds == "f":
            _finite(value, f"event_{key}", where)
    ranges = {
        "game": (arrays["games"].min(), arrays["games"].max() + 1),
        "kind": (0, len(EVENT_KINDS)),
        "step": (0, t),
        "intruder": (0, m),
        "defender": (-1, n),
    }
    for key, (low, high) in ranges.items():
        value = events[key]
        if ((value < low) | (value >= high)).any():
            raise PerimeterDefenseError(f"{where}: 'event_{key}' must lie in [{low}, {high})")
    return events


def _finite(values: np.ndarray, key: str, where: str) -> None:
    if not np.isfinite(values).all():
        raise PerimeterDefenseError(f"{where}: {key!r} must be finite; it holds NaN or inf")


def _meta(value: np.ndarray | None, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if value.shape != () or value.dtype.kind != "U":
        raise PerimeterDefenseError(f"{where}: 'meta' must be one JSON string")
    try:
        meta = json.loads(str(value), object_pairs_hook=unique_keys)
    except DuplicateKeyError as exc:
        raise PerimeterDefenseError(f"{where}: 'meta': {exc}") from None
    except (ValueError, RecursionError):
        raise PerimeterDefenseError(f"{where}: 'meta' is not JSON") from None
    if not isinstance(meta, dict):
        raise PerimeterDefenseError(f"{where}: 'meta' must be a JSON object")
    for key, types in _META_TYPES.items():
        if key in meta and (
            not isinstance(meta[key], types) or isinstance(meta[key], bool) != (bool in types)
        ):
            raise PerimeterDefenseError(
                f"{where}: meta {key!r} must be {' or '.join(t.__name__ for t in types)};"
                f" got {shorten(repr(meta[key]))}"
            )
    return meta


def _shown(value: np.ndarray) -> str:
    return shorten(repr(value.tolist()) if value.size <= 8 else f"an array of shape {value.shape}")


class Recorder:
    """Keeps every step of some games of a :class:`Game` it is attached to.

    :meth:`attach` wraps the game's ``step`` (the game itself is unchanged): before each step
    the state of the recorded games is kept, after it the targets and breaching points that
    step used. :meth:`finish` adds the final state and returns the :class:`Trajectory`.
    """

    def __init__(self, games: str = "first") -> None:
        if games not in ("first", "all"):
            raise PerimeterDefenseError(f"games must be 'first' or 'all'; got {games!r}")
        self.which = games
        self.game: Game | None = None
        self._frames: list[dict[str, np.ndarray]] = []

    def attach(self, game: Game) -> None:
        """Record ``game`` from now on."""
        self.game = game
        self._frames = []
        self._index = np.arange(game.batch if self.which == "all" else 1)
        step = game.step

        def recording_step(targets: Any, *args: Any, **kwargs: Any) -> np.ndarray:
            frame = self._state(game)
            event = step(targets, *args, **kwargs)
            idx = self._index
            n = game.defenders.shape[1]
            frame["targets"] = np.asarray(targets, dtype=np.int64)[idx].copy()
            frame["breaching"] = game.breaching[idx].copy()
            heading = getattr(game, "defender_breaching", None)
            frame["defender_breaching"] = (
                np.asarray(heading)[idx].copy()
                if heading is not None
                else np.full((len(idx), n), np.nan)
            )
            self._frames.append(frame)
            return event

        game.step = recording_step  # type: ignore[method-assign]

    def _state(self, game: Game) -> dict[str, np.ndarray]:
        idx = self._index
        return {
            "time": game.time[idx].copy(),
            "steps": game.steps[idx].copy(),
            "defenders": game.defenders[idx].copy(),
            "intruders": game.intruders[idx].copy(),
            "defender_alive": game.defender_alive[idx].copy(),
            "intruder_alive": game.intruder_alive[idx].copy(),
        }

    def finish(self, result: GameResult, meta: dict[str, Any] | None = None) -> Trajectory:
        """The recorded trajectory, ending at the state ``result`` reports."""
        game = self.game
        if game is None:
            raise PerimeterDefenseError("the recorder was never attached to a game")
        idx = self._index
        final = self._state(game)
        g, n = len(idx), game.defenders.shape[1]
        m = game.intruders.shape[1]
        final["targets"] = np.full((g, n), -1, dtype=np.int64)
        final["breaching"] = np.full((g, m), np.nan)
        final["defender_breaching"] = np.full((g, n), np.nan)
        frames = [*self._frames, final]
        stacked = {k: np.stack([f[k] for f in frames], axis=1) for k in frames[0]}
        length = result.steps[idx].astype(np.int64) + 1
        # an instant belongs to a game while its step counter still advances; later instants
        # repeat the final state
        arrays: dict[str, np.ndarray] = {}
        for key in _PER_GAME:
            values = stacked[key].copy()
            for k in range(g):
                rows = np.flatnonzero(stacked["steps"][k] < length[k] - 1)
                own = np.concatenate([rows, [len(frames) - 1]])
                values[k, : len(own)] = values[k, own]
                values[k, len(own) :] = values[k, len(own) - 1]
            arrays[key] = values
        for k in range(g):  # the final instant: nobody pursues; live intruders keep a heading
            last = int(length[k]) - 1
            if last > 0:
                alive = arrays["intruder_alive"][k, last]
                arrays["breaching"][k, last] = np.where(
                    alive, arrays["breaching"][k, last - 1], np.nan
                )
        return Trajectory(
            **arrays,
            length=length,
            games=idx.astype(np.int64),
            events=_events(arrays, result, idx, length),
            radius=game.radius,
            dt=game.config.dt,
            meta=dict(meta or {}),
        )


def _events(
    arrays: dict[str, np.ndarray], result: GameResult, idx: np.ndarray, length: np.ndarray
) -> dict[str, np.ndarray]:
    rows: list[tuple[int, int, float, int, int, int, float, float]] = []
    for k, game in enumerate(idx):
        alive = arrays["intruder_alive"][k, : int(length[k])]
        for j, outcome in enumerate(result.outcome[game]):
            if outcome not in (CAPTURED, INTRUDED):
                continue
            gone = np.flatnonzero(~alive[:, j])
            step = int(gone[0]) if gone.size else int(length[k]) - 1
            x, y = result.intruders[game, j]
            captured = outcome == CAPTURED
            rows.append(
                (
                    int(game),
                    0 if captured else 1,
                    float(arrays["time"][k, step]),
                    step,
                    j,
                    int(result.captured_by[game, j]) if captured else -1,
                    float(x),
                    float(y),
                )
            )
    rows.sort(key=lambda r: (r[0], r[3], r[4]))
    columns = list(zip(*rows)) if rows else [()] * 8
    dtypes = (np.int64, np.int8, float, np.int64, np.int64, np.int64, float, float)
    names = ("game", "kind", "time", "step", "intruder", "defender", "x", "y")
    return {name: np.asarray(col, dtype=dt) for name, col, dt in zip(names, columns, dtypes)}
