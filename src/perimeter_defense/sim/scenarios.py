"""Initial configurations of the N-vs-M game (rules section 4), and scenario files.

A scenario is a batch of ``B`` games of the same size and radius. Game ``k`` of a batch drawn
with seed ``s`` is drawn from its own generator seeded ``s + k``, so ``--seed 3 --games 1``
reproduces game 3 of ``--seed 0 --games 5``, and every policy meets the same scenarios.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError, check_finite, check_positive
from perimeter_defense.io import atomic_write_text
from perimeter_defense.reading import DuplicateKeyError, read_input_text, unique_keys
from perimeter_defense.sim.bounds import MAX_AGENTS, check_batch_size

#: Largest dome radius (m): beyond it a game's horizon, 20 R / v_A, is beyond any step budget.
MAX_RADIUS = 1e4
#: Farthest an intruder may start, in units of R (the paper's arena reaches 5 sqrt(2) R; one
#: at 1000 R needs 50 times the default horizon to arrive).
MAX_INTRUDER_DISTANCE = 1000.0
#: Largest defender azimuth magnitude at the start (rad): angles are wrapped, but 1e300 is a typo.
MAX_AZIMUTH = 4 * math.pi
#: Largest scenario file read (a 20,000-vs-20,000 scenario is about 2 MB).
MAX_SCENARIO_BYTES = 64 << 20


@dataclass(frozen=True)
class ScenarioConfig:
    """How initial configurations are drawn."""

    name: str = "paper"
    """Scenario family: `paper` (intruders on the square) or `annulus` (intruders near the dome)."""
    default_team_size: int = 10
    """N_def in R = sqrt(N / N_def): the team size at which the dome has radius 1."""
    arena_half_width: float = 5.0
    """Half-width of the intruders' square, in units of R (the paper: 10 x 10 m at R = 1)."""
    annulus_outer: float = 3.0
    """Outer radius of the `annulus` variant, in units of R."""
    annulus_inner: float = 1.0
    """Inner radius of the `annulus` variant, in units of R (1: from the dome's edge)."""
    elevation_min: float = 0.0
    """Lowest defender elevation at the start (radians); defenders are uniform by area."""
    elevation_max: float = math.pi / 2
    """Highest defender elevation at the start (radians)."""

    def __post_init__(self) -> None:
        size = self.default_team_size
        if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_AGENTS:
            raise PerimeterDefenseError(
                f"default_team_size must be an integer in [1, {MAX_AGENTS:,}]; got {size!r}"
            )
        if not 0.0 <= self.elevation_min <= self.elevation_max <= math.pi / 2:
            raise PerimeterDefenseError(
                "defender elevations need 0 <= elevation_min <= elevation_max <= pi/2; got "
                f"{self.elevation_min:.6g}, {self.elevation_max:.6g}"
            )
        if not 1.0 <= self.annulus_inner < self.annulus_outer:
            raise PerimeterDefenseError(
                "the annulus needs 1 <= annulus_inner < annulus_outer; got "
                f"{self.annulus_inner:.6g}, {self.annulus_outer:.6g}"
            )
        # every intruder lies within MAX_INTRUDER_DISTANCE R: the square's corners too
        if not (
            self.arena_half_width * math.sqrt(2) <= MAX_INTRUDER_DISTANCE
            and self.annulus_outer <= MAX_INTRUDER_DISTANCE
        ):
            raise PerimeterDefenseError(
                f"arena_half_width must be at most {MAX_INTRUDER_DISTANCE / math.sqrt(2):.6g}"
                f" and annulus_outer at most {MAX_INTRUDER_DISTANCE:g} (R); got"
                f" {self.arena_half_width:.6g}, {self.annulus_outer:.6g}"
            )
        if not self.arena_half_width > 1.0:
            raise PerimeterDefenseError(
                f"arena_half_width must exceed 1 (the dome); got {self.arena_half_width:.6g}"
            )


@dataclass
class Scenario:
    """A batch of initial configurations.

    Shapes:
        defenders: ``(B, N, 2)`` ``[azimuth, elevation]``; intruders: ``(B, M, 2)`` ``[x, y]``.
    """

    radius: float
    defenders: np.ndarray
    intruders: np.ndarray
    overrides: dict[str, float] = field(default_factory=dict)
    """Game settings a scenario file fixed (``speed_ratio``, ``capture_radius``, ``dt``)."""

    def __post_init__(self) -> None:
        self.defenders = np.asarray(self.defenders, dtype=float)
        self.intruders = np.asarray(self.intruders, dtype=float)
        check_positive("radius", self.radius)
        if self.radius > MAX_RADIUS:
            raise PerimeterDefenseError(
                f"radius must be at most {MAX_RADIUS:g} m; got {self.radius:.6g}"
            )
        for name, arr in (("defenders", self.defenders), ("intruders", self.intruders)):
            if arr.ndim != 3 or arr.shape[-1] != 2:
                raise PerimeterDefenseError(f"{name} must have shape (B, n, 2); got {arr.shape}")
            check_finite(name, arr)
        check_batch_size(self.defenders.shape[0], self.defenders.shape[1], self.intruders.shape[1])
        if self.defenders.shape[0] != self.intruders.shape[0]:
            raise PerimeterDefenseError(
                f"defenders and intruders disagree on the number of games: "
                f"{self.defenders.shape[0]} vs {self.intruders.shape[0]}"
            )
        azimuth = np.abs(self.defenders[..., 0])
        if (azimuth > MAX_AZIMUTH).any():
            raise PerimeterDefenseError(
                f"defender azimuth must lie in [-4 pi, 4 pi]; got {azimuth.max():.6g}"
            )
        far = np.abs(self.intruders).max(initial=0.0)
        if far > MAX_INTRUDER_DISTANCE * self.radius:
            raise PerimeterDefenseError(
                f"intruder coordinate {far:.6g} m is beyond {MAX_INTRUDER_DISTANCE:g} R ="
                f" {MAX_INTRUDER_DISTANCE * self.radius:.6g} m from the dome's centre"
            )
        elevation = self.defenders[..., 1]
        bad = (elevation < 0) | (elevation > np.pi / 2)
        if bad.any():
            raise PerimeterDefenseError(
                f"defender elevation must lie in [0, pi/2]; got {elevation[bad].flat[0]!r}"
            )
        r = np.hypot(self.intruders[..., 0], self.intruders[..., 1])
        inside = r <= self.radius
        if inside.any():
            raise PerimeterDefenseError(
                f"intruder at distance {r[inside].flat[0]:.6g} is not outside the dome of radius "
                f"{self.radius:.6g}"
            )

    @property
    def games(self) -> int:
        return int(self.defenders.shape[0])

    @property
    def n_defenders(self) -> int:
        return int(self.defenders.shape[1])

    @property
    def n_intruders(self) -> int:
        return int(self.intruders.shape[1])

    def game(self, k: int) -> Scenario:
        """The single-game scenario ``k`` of the batch."""
        return Scenario(
            self.radius, self.defenders[k : k + 1], self.intruders[k : k + 1], dict(self.overrides)
        )


def radius_for(team_size: int, config: ScenarioConfig = ScenarioConfig()) -> float:
    """The paper's dome radius ``R = sqrt(N / N_def)`` (paper section 5.1)."""
    return math.sqrt(team_size / config.default_team_size)


def _defenders_uniform(rng: np.random.Generator, n: int, config: ScenarioConfig) -> np.ndarray:
    # uniform by area on the dome band: sin(elevation) is uniform between the band's sines
    low, high = math.sin(config.elevation_min), math.sin(config.elevation_max)
    return np.stack([rng.uniform(-np.pi, np.pi, n), np.arcsin(rng.uniform(low, high, n))], axis=-1)


def _intruders_square(rng, m: int, radius: float, config: ScenarioConfig) -> np.ndarray:
    half = config.arena_half_width * radius
    out = np.empty((0, 2))
    while out.shape[0] < m:  # rejection of points inside the dome
        pts = rng.uniform(-half, half, size=(2 * m + 4, 2))
        out = np.concatenate([out, pts[np.hypot(pts[:, 0], pts[:, 1]) > radius]])
    return out[:m]


def _intruders_annulus(rng, m: int, radius: float, config: ScenarioConfig) -> np.ndarray:
    # uniform by area on R < r < outer * R
    outer = config.annulus_outer
    r = radius * np.sqrt(rng.uniform(config.annulus_inner**2, outer**2, m))
    r = np.maximum(r, np.nextafter(radius, np.inf))
    a = rng.uniform(-np.pi, np.pi, m)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


IntruderSampler = Callable[[np.random.Generator, int, float, ScenarioConfig], np.ndarray]

#: Scenario families by name; every command and test lists the same ones.
SCENARIOS: dict[str, IntruderSampler] = {
    "paper": _intruders_square,
    "annulus": _intruders_annulus,
}


def sample_scenario(
    n_defenders: int,
    n_intruders: int | None = None,
    seed: int = 0,
    games: int = 1,
    config: ScenarioConfig = ScenarioConfig(),
    radius: float | None = None,
) -> Scenario:
    """Draw ``games`` initial configurations; game ``k`` uses a generator seeded ``seed + k``.

    Args:
        n_defenders: team size N of the defenders (sets the radius unless ``radius`` is given).
        n_intruders: number of intruders M (default: N).
        seed: seed of game 0.
        games: batch size B.
        config: the scenario family and its parameters.
        radius: dome radius; default ``sqrt(N / N_def)``.
    """
    if config.name not in SCENARIOS:
        raise PerimeterDefenseError(
            f"unknown scenario {config.name!r}; choose one of {', '.join(SCENARIOS)}"
        )
    n_intruders = n_defenders if n_intruders is None else n_intruders
    if n_defenders < 0 or n_intruders < 0:
        raise PerimeterDefenseError(
            f"team sizes must be non-negative; got {n_defenders} defenders, {n_intruders} intruders"
        )
    if games < 1:
        raise PerimeterDefenseError(f"games must be at least 1; got {games}")
    check_batch_size(games, n_defenders, n_intruders)  # before the arrays are allocated
    if radius is None:
        radius = radius_for(max(n_defenders, 1), config)
    check_positive("radius", radius)
    sampler = SCENARIOS[config.name]
    defenders = np.empty((games, n_defenders, 2))
    intruders = np.empty((games, n_intruders, 2))
    for k in range(games):
        rng = np.random.default_rng(seed + k)
        defenders[k] = _defenders_uniform(rng, n_defenders, config)
        intruders[k] = sampler(rng, n_intruders, radius, config)
    return Scenario(radius, defenders, intruders)


_FILE_KEYS = {"radius", "defenders", "intruders", "speed_ratio", "capture_radius", "dt"}


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read a scenario file: ``{"radius", "defenders": [[az, el]...], "intruders": [[x, y]...]}``.

    Optional keys ``speed_ratio``, ``capture_radius`` and ``dt`` override the game settings.
    """
    path = Path(path)
    try:
        # integers parse as floats: a huge one becomes inf (rejected below), never an
        # OverflowError or Python's limit on integer digits
        data = json.loads(
            read_input_text(path, "scenario file", MAX_SCENARIO_BYTES),
            parse_int=float,
            object_pairs_hook=unique_keys,
        )
    except DuplicateKeyError as exc:
        raise PerimeterDefenseError(f"scenario file {str(path)!r}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise PerimeterDefenseError(
            f"scenario file {str(path)!r} is not valid JSON: {exc.msg} at line {exc.lineno}"
        ) from None
    except RecursionError:
        raise PerimeterDefenseError(f"scenario file {str(path)!r} is nested too deeply") from None
    if not isinstance(data, dict):
        raise PerimeterDefenseError(f"scenario file {str(path)!r} must hold a JSON object")
    unknown = set(data) - _FILE_KEYS
    if unknown:
        raise PerimeterDefenseError(
            f"scenario file {str(path)!r} has unknown key(s) {sorted(unknown)}; "
            f"allowed: {sorted(_FILE_KEYS)}"
        )
    for key in ("radius", "defenders", "intruders"):
        if key not in data:
            raise PerimeterDefenseError(f"scenario file {str(path)!r} lacks the key {key!r}")
    radius = _number(data["radius"], "radius", path)
    defenders = _points(data["defenders"], "defenders", path)
    intruders = _points(data["intruders"], "intruders", path)
    overrides = {
        k: _number(data[k], k, path) for k in ("speed_ratio", "capture_radius", "dt") if k in data
    }
    for key, value in overrides.items():
        check_positive(key, value)
    scenario = Scenario(radius, defenders[None], intruders[None], overrides)
    if len(defenders) == 0:  # as --defenders 0: a game without defenders has nobody to play
        raise PerimeterDefenseError(
            f"scenario file {str(path)!r} lists no defenders; a game needs at least one"
        )
    return scenario


def _number(value: object, key: str, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PerimeterDefenseError(f"{key!r} in {str(path)!r} must be a number; got {value!r}")
    return float(value)


def _points(value: object, key: str, path: Path) -> np.ndarray:
    if not isinstance(value, list) or not all(
        isinstance(p, list)
        and len(p) == 2
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)
        for p in value
    ):
        raise PerimeterDefenseError(
            f"{key!r} in {str(path)!r} must be a list of [a, b] number pairs"
        )
    return np.asarray(value, dtype=float).reshape(-1, 2)


def save_scenario(scenario: Scenario, path: str | os.PathLike, game: int = 0) -> None:
    """Write game ``game`` of ``scenario`` as a scenario file (atomically)."""
    data: dict[str, object] = {
        "radius": scenario.radius,
        "defenders": scenario.defenders[game].tolist(),
        "intruders": scenario.intruders[game].tolist(),
    }
    data.update(scenario.overrides)
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
