"""Result rows of played games: one typed row per game, an append-only log, CSV and JSON files.

A :class:`ResultRow` is the single declaration of a row's columns and their types; the CSV
writer, the readers and the tables all go through it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, get_type_hints

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import append_durably, atomic_write_text, open_log
from perimeter_defense.reading import (
    DuplicateKeyError,
    read_input_bytes,
    read_input_text,
    read_json,
    shorten,
    unique_keys,
)

RESULTS_LOG = "results.jsonl"
RESULTS_CSV = "results.csv"
RESULTS_JSON = "results.json"
CONFIG_JSON = "config.json"


@dataclass(frozen=True)
class ResultRow:
    """One played game: who played, under which rules, and how it ended."""

    policy: str
    """Registered policy name (with its options, e.g. ``greedy --negotiate``)."""
    team_size: int
    """N defenders."""
    n_intruders: int
    """M intruders."""
    trial: int
    """Index of the trial within its (policy, size) group."""
    seed: int
    """Seed of the scenario and of the policy's randomness."""
    captures: int
    """Intruders captured."""
    intrusions: int
    """Intruders that reached the dome."""
    unresolved: int
    """Intruders still alive at the horizon."""
    time: float
    """Simulated time at the end (s)."""
    steps: int
    """Game steps played."""
    wall_clock: float
    """Seconds the game took to play (the one field that varies between runs)."""
    radius: float
    """Dome radius R (m)."""
    scenario: str
    """Scenario family."""
    intruder_strategy: str
    """Intruders' strategy."""
    replan_every: int
    """Re-planning interval (steps)."""
    n_intruder_features: int
    """N_A^f."""
    checkpoint: str | None
    """Checkpoint a learned policy played; empty for the shipped one."""
    dt: float
    """Time step (s)."""
    capture_radius: float
    """Capture radius (m)."""
    speed_ratio: float
    """nu = v_A / v_D."""
    t_max: float | None
    """Horizon (s); empty for the default."""

    def to_dict(self) -> dict[str, Any]:
        """The row as a plain dict, columns in :data:`ROW_FIELDS` order."""
        return asdict(self)


#: Columns of a result row, in the order the CSV writes them.
ROW_FIELDS = tuple(f.name for f in fields(ResultRow))
#: Fields that vary between runs of the same cell (everything else is reproducible).
NONDETERMINISTIC_FIELDS = ("wall_clock",)
_TYPES = {
    name: (int if "int" in str(hint) else float if "float" in str(hint) else str)
    for name, hint in get_type_hints(ResultRow).items()
}


def parse_field(name: str, text: str | None) -> Any:
    """A CSV cell read back as the type :class:`ResultRow` declares; empty is ``None``."""
    if text == "" or text is None:
        return None
    return _TYPES.get(name, str)(text)


def check_row(row: object) -> str | None:
    """Why ``row`` is not a result row (a missing column, or a value of the wrong type), or
    ``None`` when it is one."""
    if not isinstance(row, dict):
        return f"a row must be a JSON object; got {shorten(repr(row))}"
    for name in ROW_FIELDS:
        if name not in row:
            return f"the row lacks {name!r}"
        value, kind = row[name], _TYPES[name]
        if value is None and name in _OPTIONAL:
            continue
        if kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif kind is float:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            ok = ok and math.isfinite(value)
        else:
            ok = isinstance(value, str)
        if not ok:
            return f"{name!r} must be {_TYPE_NAMES[kind]}; got {shorten(repr(value))}"
    return None


_OPTIONAL = {f.name for f in fields(ResultRow) if "None" in str(get_type_hints(ResultRow)[f.name])}
_TYPE_NAMES = {int: "an integer", float: "a finite number", str: "a string"}


class ResultsLog:
    """Append-only JSON-lines log of finished cells; a torn last line is dropped on load.

    The log is read as a regular file of at most :data:`~perimeter_defense.reading.MAX_INPUT_BYTES`
    and written in place, never through a symbolic link; every row is checked against
    :class:`ResultRow` as it is read.
    """

    def __init__(self, path: str | os.PathLike, repair: bool = True) -> None:
        """``repair=False``: only check the log (a reader that does not hold the run's lock
        must not cut a line another run is writing)."""
        self.path = Path(path)
        self.rows: dict[str, dict[str, Any]] = {}
        self._load(repair)

    def _load(self, repair: bool = True) -> None:
        if not self.path.exists() and not self.path.is_symlink():
            return
        # refuses a link (the appends would not follow it) before reading through it
        os.close(open_log(self.path, "results log", os.O_RDONLY))
        data = read_input_bytes(self.path, "results log")
        good = 0  # bytes up to the end of the last complete, well-formed line
        lines = data.split(b"\n")
        entries: list[tuple[int, Any, Any]] = []
        for k, line in enumerate(lines):
            last = k == len(lines) - 1
            if not line.strip():
                if not last:
                    good += len(line) + 1
                continue
            try:
                entry = json.loads(line, object_pairs_hook=unique_keys)
                key, row = entry["key"], entry["row"]
            except DuplicateKeyError as exc:
                raise PerimeterDefenseError(
                    f"results log {str(self.path)!r} line {k + 1}: {exc}; delete the line"
                ) from None
            except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, RecursionError):
                if last or all(not rest.strip() for rest in lines[k + 1 :]):
                    break  # a write cut short by a crash
                raise PerimeterDefenseError(
                    f"results log {str(self.path)!r} is corrupt at line {k + 1}"
                ) from None
            entries.append((k + 1, key, row))
            if last:  # well-formed but without its newline: keep it, finish the line
                good += len(line)
                break
            good += len(line) + 1
        # every line parses; now each must be a row (a torn line above is not an error)
        for number, key, row in entries:
            problem = (
                f"the key must be a string; got {shorten(repr(key))}"
                if not isinstance(key, str)
                else check_row(row)
            )
            if problem:
                raise PerimeterDefenseError(
                    f"results log {str(self.path)!r} line {number}: {problem}; delete the line"
                    " (its game is played again) or the log"
                )
            self.rows.setdefault(key, row)
        if repair and (good < len(data) or (data and not data.endswith(b"\n"))):
            fd = open_log(self.path, "results log", os.O_RDWR)
            try:
                os.ftruncate(fd, good)
                if good and not data[:good].endswith(b"\n"):
                    os.pwrite(fd, b"\n", good)
                os.fsync(fd)
            finally:
                os.close(fd)

    def __contains__(self, key: str) -> bool:
        return key in self.rows

    def append(self, key: str, row: dict[str, Any]) -> None:
        """Record a finished cell durably (flushed and fsynced before returning)."""
        line = json.dumps({"key": key, "row": row}, sort_keys=True) + "\n"
        append_durably(self.path, "results log", line)
        self.rows[key] = row


def rows_to_csv(rows: Sequence[dict[str, Any]]) -> str:
    """Tidy CSV text of result rows, columns in :data:`ROW_FIELDS` order."""
    buffer = io.StringIO()
    extra = sorted({k for row in rows for k in row} - set(ROW_FIELDS))
    writer = csv.DictWriter(buffer, fieldnames=[*ROW_FIELDS, *extra], lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buffer.getvalue()


def write_rows(rows: Sequence[dict[str, Any]], out: Path) -> None:
    """Write ``results.csv`` and ``results.json`` into ``out`` atomically."""
    atomic_write_text(out / RESULTS_CSV, rows_to_csv(rows))
    atomic_write_text(out / RESULTS_JSON, json.dumps(list(rows), indent=1) + "\n")


def load_rows(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Read result rows from a ``.csv`` or ``.json`` results file (or a folder holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_JSON if (path / RESULTS_JSON).exists() else path / RESULTS_CSV
    if not path.exists():
        raise PerimeterDefenseError(f"results file {str(path)!r} does not exist")
    if path.suffix.lower() == ".json":
        rows = read_json(path, "results file")
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise PerimeterDefenseError(f"{str(path)!r} must hold a list of row objects")
        return rows
    if path.suffix.lower() != ".csv":
        raise PerimeterDefenseError(f"results file must be .csv or .json; got {str(path)!r}")
    text = read_input_text(path, "results file")
    reader = csv.DictReader(io.StringIO(text, newline=""))
    rows = [{k: parse_field(k, v) for k, v in raw.items()} for raw in reader]
    for row in rows:
        for key in ("policy", "team_size", "captures"):
            if row.get(key) is None:
                raise PerimeterDefenseError(f"{str(path)!r}: every row needs {key!r}")
    return rows


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """A row without its run-dependent fields, for comparing two runs of the same cell."""
    return {k: v for k, v in row.items() if k not in NONDETERMINISTIC_FIELDS}
