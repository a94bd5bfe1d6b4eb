"""Resource bounds of a run, checked before any work: no run may go on for ever.

A game takes ``t_max / dt`` steps at most and holds ``N`` defenders and ``M`` intruders per game;
a run plays a bounded number of games at once. Each bound names the options that set it, so a
typo such as ``--dt 1e-9`` or ``--games 1000000000`` is a one-line error instead of a run that
never ends or runs out of memory. :func:`estimate_run` projects the time and memory of a run (and
the size of its trajectory) from the game sizes, for the one-line estimate the command line
prints before a long run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from perimeter_defense.errors import PerimeterDefenseError

if TYPE_CHECKING:
    from perimeter_defense.sim.game import GameConfig

#: Most steps one game may take (the default 10-vs-10 game takes about 2,000 at most).
MAX_STEPS = 2_000_000
#: Most agents on either side of one game.
MAX_AGENTS = 20_000
#: Most games played at once (``simulate --games``): every game's state is held in memory.
MAX_GAMES = 10_000
#: Most agents of all the games played at once, both sides together.
MAX_BATCH_AGENTS = 2_000_000
#: Most seeded trials per policy and size (``evaluate --trials``).
MAX_TRIALS = 100_000
#: Most games of one sweep (policies x sizes x trials): each is a row held in memory and logged.
MAX_SWEEP_GAMES = 1_000_000
#: Largest seed of every command and config file: PyTorch seeds its generators with 64-bit
#: integers, and the commands derive more seeds from one (seed + game, seed + round).
MAX_SEED = 2**63 - 1
#: A run projected past either is announced on stderr before it starts.
ANNOUNCE_SECONDS = 60.0
ANNOUNCE_BYTES = 1 << 30

#: Rough seconds of one step of one game per pair of agents and per agent (2 cores; the
#: expert solves a matching over every pair, the other policies look at a few candidates).
_PAIR_SECONDS = {"expert": 6.5e-7}
_DEFAULT_PAIR_SECONDS = 1e-8
_AGENT_SECONDS = 5e-5
_STEP_SECONDS = 2e-3
#: Motion and capture checks per agent and step (1.2 ms per step at 1000 vs 1000).
_MOVE_SECONDS = 1.5e-6
#: Bytes of the process before any game (Python, numpy, numba).
_BASE_BYTES = 150e6
#: Bytes a step holds per pair of agents (payoff and mask matrices of the batch).
_PAIR_BYTES = 48
#: Bytes a recorded instant takes per defender and per intruder, and per game (float64
#: angles, positions and breaching points, int64 targets, bool flags, the time).
_TRAJECTORY_DEFENDER_BYTES = 2 * 8 + 3 * 8 + 1 + 8 + 8
_TRAJECTORY_INTRUDER_BYTES = 2 * 8 + 1 + 8
_TRAJECTORY_INSTANT_BYTES = 8


def game_steps(t_max: float, dt: float) -> int:
    """Steps a game of horizon ``t_max`` takes at most (the game stops once ``time >= t_max``)."""
    return max(1, math.ceil(t_max / dt - 1e-9 / dt))


def check_game_size(n_defenders: int, n_intruders: int, t_max: float, config: GameConfig) -> None:
    """Raise, naming the options, if a game would exceed :data:`MAX_STEPS` or
    :data:`MAX_AGENTS`."""
    for side, count in (("defenders", n_defenders), ("intruders", n_intruders)):
        if count > MAX_AGENTS:
            raise PerimeterDefenseError(
                f"{count:,} {side} per game exceeds the limit of {MAX_AGENTS:,}"
                " (--team-size / --intruders)"
            )
    ratio = t_max / config.dt
    if ratio > MAX_STEPS:
        steps = f"{game_steps(t_max, config.dt):,}" if ratio < 1e15 else f"{ratio:.3g}"
        longest = MAX_STEPS * config.dt
        if config.t_max is not None:
            fix = f"lower --t-max to at most {longest:.6g} s or raise --dt"
        else:
            fix = (
                f"raise --dt, or give --t-max of at most {longest:.6g} s instead of the default"
                f" horizon 20 R / v_A (speed ratio {config.speed_ratio:.6g}, dome radius set by"
                " the scenario)"
            )
        raise PerimeterDefenseError(
            f"a game of t_max = {t_max:.10g} s at dt = {config.dt:.6g} s would take {steps}"
            f" steps, over the limit of {MAX_STEPS:,}; {fix}"
        )


def check_batch_size(games: int, n_defenders: int, n_intruders: int) -> None:
    """Raise if ``games`` games of this size played at once exceed :data:`MAX_GAMES` or
    :data:`MAX_BATCH_AGENTS`."""
    if games > MAX_GAMES:
        raise PerimeterDefenseError(
            f"{games:,} games at once exceeds the limit of {MAX_GAMES:,} (--games): every game's"
            " state is held in memory; play more with evaluate --trials or several runs"
        )
    agents = games * (n_defenders + n_intruders)
    if agents > MAX_BATCH_AGENTS:
        raise PerimeterDefenseError(
            f"{games:,} games of {n_defenders:,} vs {n_intruders:,} hold {agents:,} agents at"
            f" once, over the limit of {MAX_BATCH_AGENTS:,}; lower --games or the team size"
        )


def check_sweep_size(trials: int, games: int) -> None:
    """Raise if a sweep's ``trials`` per cell or ``games`` in all exceed their limits."""
    if trials > MAX_TRIALS:
        raise PerimeterDefenseError(
            f"--trials {trials:,} exceeds the limit of {MAX_TRIALS:,} per policy and size"
        )
    if games > MAX_SWEEP_GAMES:
        raise PerimeterDefenseError(
            f"the sweep would play {games:,} games (policies x sizes x --trials), over the limit"
            f" of {MAX_SWEEP_GAMES:,}: every game is a row held in memory and logged; split it"
            " into several --out folders"
        )


@dataclass(frozen=True)
class Estimate:
    """A rough upper bound on what a run costs: games played to their horizon."""

    seconds: float
    memory_bytes: float
    trajectory_bytes: float = 0.0

    def __add__(self, other: Estimate) -> Estimate:
        return Estimate(
            self.seconds + other.seconds,
            max(self.memory_bytes, other.memory_bytes),
            self.trajectory_bytes + other.trajectory_bytes,
        )

    @property
    def worth_announcing(self) -> bool:
        """Projected over :data:`ANNOUNCE_SECONDS` or :data:`ANNOUNCE_BYTES` of memory or
        output."""
        return (
            self.seconds > ANNOUNCE_SECONDS
            or self.memory_bytes > ANNOUNCE_BYTES
            or self.trajectory_bytes > ANNOUNCE_BYTES
        )


def estimate_run(
    policy: str,
    n_defenders: int,
    n_intruders: int,
    steps: int,
    games: int = 1,
    recorded_games: int = 0,
    replan_every: int = 1,
) -> Estimate:
    """Projected time, memory and trajectory size of ``games`` games played at once for
    ``steps`` steps by ``policy`` (a registered name; unknown names cost as a baseline), with
    ``recorded_games`` of them recorded every step, the policy deciding every
    ``replan_every`` steps (the motion of every agent is paid at every step)."""
    pairs = games * n_defenders * n_intruders
    agents = games * (n_defenders + n_intruders)
    per_step = (
        _STEP_SECONDS
        + _MOVE_SECONDS * agents
        + (_PAIR_SECONDS.get(policy, _DEFAULT_PAIR_SECONDS) * pairs + _AGENT_SECONDS * agents)
        / max(replan_every, 1)
    )
    instant = (
        _TRAJECTORY_INSTANT_BYTES
        + _TRAJECTORY_DEFENDER_BYTES * n_defenders
        + _TRAJECTORY_INTRUDER_BYTES * n_intruders
    )
    trajectory = float(recorded_games * (steps + 1) * instant)
    # the recording is held in memory, then stacked into arrays once
    memory = _BASE_BYTES + _PAIR_BYTES * pairs + 64 * agents + 2 * trajectory
    return Estimate(per_step * steps, memory, trajectory)


def describe(estimate: Estimate) -> str:
    """``about 2.5 h and 3.1 GB of memory`` (and the trajectory's size when there is one)."""
    text = f"about {_duration(estimate.seconds)} and {_size(estimate.memory_bytes)} of memory"
    if estimate.trajectory_bytes:
        text += f", a trajectory of {_size(estimate.trajectory_bytes)} before compression"
    return text


def _duration(seconds: float) -> str:
    for unit, size in (("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def _size(count: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if count >= size:
            return f"{count / size:.3g} {unit}"
    return f"{count / 1e3:.3g} kB"
