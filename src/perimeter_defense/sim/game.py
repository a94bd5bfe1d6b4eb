"""The batched N-vs-M game (rules section 3): ``B`` games stepped together.

State is batch-first: defenders ``(B, N, 2)`` as ``[azimuth, elevation]`` on the dome,
intruders ``(B, M, 2)`` as ground ``[x, y]``, alive masks ``(B, N)`` and ``(B, M)``. A step is
vectorised over games and agents; only the rare capture events are resolved pair by pair.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import sparse

from perimeter_defense.errors import PerimeterDefenseError, check_positive
from perimeter_defense.reading import shorten
from perimeter_defense.sim.bounds import check_game_size
from perimeter_defense.sim.geometry import dome_to_cartesian
from perimeter_defense.sim.motion import move_on_dome, move_on_ground
from perimeter_defense.sim.outcome import (
    ACTIVE,
    CAPTURED,
    INTRUDED,
    UNRESOLVED,
    GameResult,
    Snapshot,
)
from perimeter_defense.sim.payoffs import csr_argmin, lazy_argmin, negative_payoffs, solve_matrix
from perimeter_defense.sim.perception import (
    Observation,
    PerceptionConfig,
    observe,
    sparse_path,
)
from perimeter_defense.sim.quadrotor import DEFENDER_DYNAMICS, Vehicles, point_summary
from perimeter_defense.sim.scenarios import Scenario
from perimeter_defense.sim.solver import solve_pairs
from perimeter_defense.sim.spatial import threat_argmin

#: Intruder strategies (rules section 3).
INTRUDER_STRATEGIES = ("matched", "threat", "radial")

#: The arrays of :class:`Game` with one row per game (its vehicles keep their own).
ROW_STATE = (
    "defenders",
    "intruders",
    "defender_alive",
    "intruder_alive",
    "outcome",
    "captured_by",
    "steps",
    "time",
    "breaching",
    "defender_breaching",
)


@dataclass(frozen=True)
class GameConfig:
    """Rules and integration settings of the N-vs-M game."""

    defender_speed: float = 1.0
    """v_D, along the dome surface (m/s)."""
    intruder_speed: float = 1.0
    """v_A, on the ground (m/s)."""
    capture_radius: float = 0.02
    """eps: 3-D distance at which a defender and an intruder consume each other (m)."""
    dt: float = 0.01
    """Time step (s); must satisfy max(v_D, v_A) * dt <= eps / 2 so no capture is stepped over."""
    t_max: float | None = None
    """Horizon (s); default 20 R / v_A, beyond any straight run from the arena to the dome."""
    intruder_strategy: str = "matched"
    """How intruders pick their breaching point: matched, threat or radial."""
    replan_every: int = 1
    """Re-run the policy every this many steps (and right after any capture or intrusion)."""
    defender_dynamics: str = "point"
    """point (ideal points on the dome) or quadrotor (vehicles tracking them; sim.quadrotor)."""

    def horizon(self, radius: float) -> float:
        """The horizon of a game on a dome of ``radius`` metres: ``t_max``, or 20 R / v_A."""
        return self.t_max if self.t_max is not None else 20 * radius / self.intruder_speed

    def __post_init__(self) -> None:
        for name in ("defender_speed", "intruder_speed", "capture_radius", "dt"):
            check_positive(name, getattr(self, name))
        if self.t_max is not None:
            check_positive("t_max", self.t_max)
        if max(self.defender_speed, self.intruder_speed) * self.dt > self.capture_radius / 2:
            raise PerimeterDefenseError(
                f"dt={self.dt!r} is too large: max(v_D, v_A) * dt must be at most "
                f"capture_radius / 2 = {self.capture_radius / 2!r}"
            )
        if self.intruder_strategy not in INTRUDER_STRATEGIES:
            raise PerimeterDefenseError(
                f"unknown intruder strategy {self.intruder_strategy!r}; choose one of "
                f"{', '.join(INTRUDER_STRATEGIES)}"
            )
        if self.defender_dynamics not in DEFENDER_DYNAMICS:
            raise PerimeterDefenseError(
                f"unknown defender dynamics {self.defender_dynamics!r}; choose one of "
                f"{', '.join(DEFENDER_DYNAMICS)}"
            )
        if not isinstance(self.replan_every, int) or self.replan_every < 1:
            raise PerimeterDefenseError(
                f"replan_every must be an integer >= 1; got {self.replan_every!r}"
            )

    @property
    def speed_ratio(self) -> float:
        """nu = v_A / v_D."""
        return self.intruder_speed / self.defender_speed


class Game:
    """A batch of ``B`` N-vs-M games, advanced one step at a time.

    Attributes:
        defenders: ``(B, N, 2)`` azimuth and elevation.
        intruders: ``(B, M, 2)`` ground position.
        defender_alive: ``(B, N)``; intruder_alive: ``(B, M)``.
        outcome: ``(B, M)``; captured_by: ``(B, M)``; steps ``(B,)``; time ``(B,)``.
    """

    def __init__(
        self,
        scenario: Scenario,
        config: GameConfig = GameConfig(),
        perception: PerceptionConfig = PerceptionConfig(),
    ) -> None:
        self.config = config
        self.perception_config = perception
        self.radius = float(scenario.radius)
        self.defenders = scenario.defenders.copy()
        self.intruders = scenario.intruders.copy()
        b, n = self.defenders.shape[:2]
        m = self.intruders.shape[1]
        self.defender_alive = np.ones((b, n), dtype=bool)
        self.intruder_alive = np.ones((b, m), dtype=bool)
        self.outcome = np.full((b, m), ACTIVE, dtype=np.int8)
        self.captured_by = np.full((b, m), -1, dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.time = np.zeros(b)
        self.t_max = config.horizon(self.radius)
        check_game_size(n, m, self.t_max, config)
        self.breaching = np.full((b, m), np.nan)
        self.defender_breaching = np.full((b, n), np.nan)
        self._cache: dict[str, object] = {}
        self.vehicles = (
            Vehicles(self.defenders, self.radius, config.dt)
            if config.defender_dynamics == "quadrotor"
            else None
        )

    @property
    def batch(self) -> int:
        return int(self.defenders.shape[0])

    def reset_rows(self, which: object, scenario: Scenario) -> None:
        """Start the games where ``which`` is true anew from ``scenario``; the others go on.

        ``which``: ``(B,)`` bool (see :func:`row_mask`); ``scenario``: one game per true entry,
        in order, with this game's team sizes and radius. Each chosen row then holds what
        ``Game(scenario, ...)`` holds, its vehicles' state and tracking statistics included.
        """
        which = row_mask(which, self.batch)
        self._check_fresh(which, scenario)
        fresh = Game(scenario, self.config, self.perception_config)
        for name in ROW_STATE:
            getattr(self, name)[which] = getattr(fresh, name)
        if self.vehicles is not None and fresh.vehicles is not None:
            self.vehicles.reset_rows(which, fresh.vehicles)
        self.clear_cache()  # the observation and payoffs of the old rows

    def _check_fresh(self, which: np.ndarray, scenario: Scenario) -> None:
        """Refuse a scenario that does not fit the rows it would fill."""
        if not isinstance(scenario, Scenario):
            raise PerimeterDefenseError(
                f"reset_rows needs a Scenario; got {shorten(repr(scenario))}"
            )
        want = (int(which.sum()), *self.defenders.shape[1:2], self.intruders.shape[1])
        got = (scenario.games, scenario.n_defenders, scenario.n_intruders)
        if got != want:
            raise PerimeterDefenseError(
                f"the scenario holds {got[0]} game(s) of {got[1]} vs {got[2]}; the reset needs "
                f"{want[0]} of {want[1]} vs {want[2]}"
            )
        if not np.isclose(scenario.radius, self.radius):
            raise PerimeterDefenseError(
                f"a partial reset must keep the dome radius {self.radius!r}; the scenario's "
                f"is {float(scenario.radius)!r}"
            )

    @property
    def done(self) -> np.ndarray:
        """``(B,)`` bool: no intruder alive, or the horizon reached."""
        return ~self.intruder_alive.any(axis=1) | (self.time >= self.t_max - 1e-9)

    # -- quantities shared by the policies and the intruders within one step ----------------
    def clear_cache(self) -> None:
        """Forget the observation and payoffs computed at this state (recomputed when asked)."""
        self._cache.clear()

    def payoffs(self) -> np.ndarray:
        """``(B, N, M)`` payoff of every pair of alive agents, ``+inf`` where either is dead."""
        if "payoffs" not in self._cache:
            self._cache["payoffs"] = solve_matrix(
                self.defenders,
                self.intruders,
                self.radius,
                self.config.speed_ratio,
                self.alive_pairs(),
            )[1]
        return self._cache["payoffs"]  # type: ignore[return-value]

    def alive_pairs(self) -> np.ndarray:
        """``(B, N, M)`` bool: both agents of the pair are alive."""
        return self.defender_alive[:, :, None] & self.intruder_alive[:, None, :]

    def negative_payoffs(self) -> np.ndarray:
        """``(B, N, M)`` payoff of alive pairs that can be negative, ``+inf`` elsewhere.

        What the expert needs, at a fraction of the cost of :meth:`payoffs`: pairs whose
        radial lower bound is already non-negative are not solved.
        """
        if "payoffs" in self._cache:
            return np.where(self.payoffs() < 0, self.payoffs(), np.inf)
        if "negative" not in self._cache:
            self._cache["negative"] = negative_payoffs(
                self.defenders,
                self.intruders,
                self.alive_pairs(),
                self.radius,
                self.config.speed_ratio,
            )
        return self._cache["negative"]  # type: ignore[return-value]

    def lowest_payoff(self, allowed: np.ndarray, over: str) -> tuple[np.ndarray, np.ndarray]:
        """Argmin and min of the payoff over ``allowed`` alive pairs (see ``lazy_argmin``).

        ``over="defenders"``: ``(B, M)``, each intruder's most threatening defender;
        ``over="intruders"``: ``(B, N)``, each defender's lowest-payoff intruder.
        """
        return lazy_argmin(
            self.defenders,
            self.intruders,
            allowed & self.alive_pairs(),
            self.radius,
            self.config.speed_ratio,
            over=over,
        )

    def observation(self) -> Observation:
        """Perception of every defender at the current state (rules section 5)."""
        if "observation" not in self._cache:
            self._cache["observation"] = observe(
                self.defenders,
                self.intruders,
                self.radius,
                self.defender_alive,
                self.intruder_alive,
                self.perception_config,
            )
        return self._cache["observation"]  # type: ignore[return-value]

    # -- dynamics -------------------------------------------------------------------------
    def lowest_payoff_lists(self, lists: sparse.csr_array) -> tuple[np.ndarray, np.ndarray]:
        """Each defender's lowest-payoff intruder among the alive ones of its row of ``lists``.

        ``lists``: ``(B N, M)`` sparse, row ``g N + i`` the intruders defender ``i`` of game
        ``g`` may choose. Equal to :meth:`lowest_payoff` with ``over="intruders"`` on the same
        allowed pairs; returns two ``(B, N)`` arrays.
        """
        b, n = self.defender_alive.shape
        lists = lists.tocsr()
        row_of = np.repeat(np.arange(b * n), np.diff(lists.indptr))
        cols = lists.indices.astype(np.int64)
        keep = self.defender_alive.ravel()[row_of] & self.intruder_alive[row_of // max(n, 1), cols]
        row_of, cols = row_of[keep], cols[keep]
        indptr = np.r_[0, np.cumsum(np.bincount(row_of, minlength=b * n))]
        index, value = csr_argmin(
            self.defenders,
            self.intruders,
            np.repeat(np.arange(b), n),
            np.tile(np.arange(n), b),
            indptr,
            cols,
            self.radius,
            self.config.speed_ratio,
            over="intruders",
        )
        return index.reshape(b, n), value.reshape(b, n)

    def intruder_opponents(self, targets: np.ndarray, method: str | None = None) -> np.ndarray:
        """``(B, M)`` the defender each intruder plays against, ``-1`` for none (runs radially).

        ``method``: ``"dense"`` (the reference: lazy searches over all ``N M`` pairs),
        ``"sparse"`` (the assigned defenders by list, the most threatening one by a
        branch-and-bound over a tree, :func:`~perimeter_defense.sim.spatial.threat_argmin`)
        or ``None``, sparse above ``SPARSE_PAIRS_ABOVE`` pairs per game; the same answer.
        """
        strategy = self.config.intruder_strategy
        b, m = self.intruder_alive.shape
        n = self.defenders.shape[1]
        if strategy == "radial" or n == 0:
            return np.full((b, m), -1, dtype=np.int64)
        if method is None:
            method = "sparse" if sparse_path(n * m) else "dense"
        if method == "sparse":
            return self._opponents_sparse(targets)
        unmatched = np.ones((b, m), dtype=bool)
        matched = np.full((b, m), -1, dtype=np.int64)
        if strategy == "matched":
            # against the assigned defender with the lowest payoff, if any
            chosen = (targets[:, :, None] == np.arange(m)[None, None, :]) & self.alive_pairs()
            if chosen.any():
                matched, _ = self.lowest_payoff(chosen, over="defenders")
            unmatched = matched < 0
        # otherwise against the most threatening defender: the lowest payoff of all
        threat, _ = self.lowest_payoff(
            np.broadcast_to(unmatched[:, None, :], self.alive_pairs().shape), over="defenders"
        )
        return np.where(unmatched, threat, matched)

    def _opponents_sparse(self, targets: np.ndarray) -> np.ndarray:
        b, m = self.intruder_alive.shape
        nu = self.config.speed_ratio
        matched = np.full((b, m), -1, dtype=np.int64)
        if self.config.intruder_strategy == "matched":
            safe = np.maximum(targets, 0)
            gi, di = np.nonzero(
                (targets >= 0)
                & self.defender_alive
                & self.intruder_alive[np.arange(b)[:, None], safe]
            )
            if gi.size:
                aj = targets[gi, di]
                order = np.lexsort((di, aj, gi))
                gi, di, aj = gi[order], di[order], aj[order]
                first = np.flatnonzero(np.r_[True, (gi[1:] != gi[:-1]) | (aj[1:] != aj[:-1])])
                indptr = np.r_[first, gi.size]
                best, _ = csr_argmin(
                    self.defenders,
                    self.intruders,
                    gi[first],
                    aj[first],
                    indptr,
                    di,
                    self.radius,
                    nu,
                    over="defenders",
                )
                matched[gi[first], aj[first]] = best
        unmatched = matched < 0
        threat, _ = threat_argmin(
            self.defenders,
            self.intruders,
            self.defender_alive,
            unmatched & self.intruder_alive,
            self.radius,
            nu,
        )
        return np.where(unmatched, threat, matched)

    def step(
        self,
        targets: np.ndarray,
        opponents: np.ndarray | None = None,
        headings: np.ndarray | None = None,
        intruder_headings: np.ndarray | None = None,
        frozen: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance every unfinished game by ``dt``.

        Args:
            targets: ``(B, N)`` target intruder of each defender, ``-1`` to hold.
            opponents: ``(B, M)`` defender each intruder plays against; default from the
                intruder strategy.
            headings: optional ``(B, N)`` azimuth of a base-circle point each defender heads
                for along the great circle, whatever its target; NaN where the defender
                follows its target instead (continuous actions of the environment).
            intruder_headings: optional ``(B, M)`` azimuth of the base-circle point each
                intruder runs to in a straight line, whatever its opponent; NaN where the
                intruder follows its strategy (intruders as learning agents).
            frozen: optional ``(B,)`` bool, games that stand still this step although they
                are not over (finished games of an environment, waiting for their reset).

        Returns:
            ``(B,)`` bool, games in which an agent was consumed this step.
        """
        cfg = self.config
        b, n = self.defender_alive.shape
        targets = np.asarray(targets, dtype=np.int64)
        if targets.shape != (b, n):
            raise PerimeterDefenseError(f"targets must have shape {(b, n)}; got {targets.shape}")
        active = ~self.done
        if frozen is not None:
            active &= ~row_mask(frozen, b, "frozen")
        if opponents is None:
            opponents = self.intruder_opponents(targets)
        nu = cfg.speed_ratio
        bi = np.arange(b)[:, None]

        # 3. defenders: toward the optimal breaching point of (defender, target)
        moving = (targets >= 0) & self.defender_alive & active[:, None]
        moving &= self.intruder_alive[bi, np.maximum(targets, 0)]
        theta_d = np.full((b, n), np.nan)
        if moving.any():
            pb, pi = np.nonzero(moving)
            th, _ = solve_pairs(
                self.defenders[pb, pi],
                self.intruders[pb, targets[pb, pi]],
                self.radius,
                nu,
                validate=False,
            )
            theta_d[pb, pi] = th
        if headings is not None:
            headings = np.asarray(headings, dtype=float)
            if headings.shape != (b, n):
                raise PerimeterDefenseError(
                    f"headings must have shape {(b, n)}; got {headings.shape}"
                )
            steered = np.isfinite(headings) & self.defender_alive & active[:, None]
            theta_d = np.where(steered, headings, theta_d)
            moving |= steered
        # 4. intruders: toward their breaching point (computed before anyone moves)
        live = self.intruder_alive & active[:, None]
        theta_a = np.arctan2(self.intruders[..., 1], self.intruders[..., 0])  # radial default
        has_opp = (opponents >= 0) & live
        if has_opp.any():
            ob, oj = np.nonzero(has_opp)
            th, _ = solve_pairs(
                self.defenders[ob, opponents[ob, oj]],
                self.intruders[ob, oj],
                self.radius,
                nu,
                validate=False,
            )
            theta_a[ob, oj] = th
        if intruder_headings is not None:
            intruder_headings = np.asarray(intruder_headings, dtype=float)
            if intruder_headings.shape != theta_a.shape:
                raise PerimeterDefenseError(
                    f"intruder_headings must have shape {theta_a.shape}; "
                    f"got {intruder_headings.shape}"
                )
            theta_a = np.where(np.isfinite(intruder_headings), intruder_headings, theta_a)
        self.breaching = np.where(live, theta_a, np.nan)
        self.defender_breaching = theta_d

        planned = self.defenders
        self.defenders = np.where(
            moving[..., None],
            move_on_dome(self.defenders, theta_d, cfg.defender_speed * cfg.dt / self.radius),
            self.defenders,
        )
        if self.vehicles is not None:  # quadrotors track the plan; captures use their positions
            self.vehicles.track(planned, self.defenders, self.defender_alive & active[:, None])
        new_int, reached = move_on_ground(
            self.intruders, theta_a, self.radius, cfg.intruder_speed * cfg.dt
        )
        self.intruders = np.where(live[..., None], new_int, self.intruders)
        reached &= live

        # 5. captures, one-to-one, nearest pairs first. Only an intruder within eps of the base
        # circle and a defender within eps of the ground can meet, so only those are compared.
        event = np.zeros(b, dtype=bool)
        eps = cfg.capture_radius
        near_a = live & (
            np.hypot(self.intruders[..., 0], self.intruders[..., 1]) <= self.radius + eps
        )
        near_d = self.defender_alive & (self.radius * np.sin(self.defenders[..., 1]) <= eps)
        if self.vehicles is not None:
            xyz = self.vehicles.positions
            near_d = self.defender_alive & (xyz[..., 2] <= eps)
            reach = np.hypot(xyz[..., 0], xyz[..., 1]).max(initial=self.radius) + eps
            near_a = live & (np.hypot(self.intruders[..., 0], self.intruders[..., 1]) <= reach)
        if near_a.any() and near_d.any():
            # near pairs only: rarely more than a few agents per game are near the perimeter
            db, di = np.nonzero(near_d)
            ab, aj = np.nonzero(near_a)
            same = db[:, None] == ab[None, :]
            pd, pa = np.nonzero(same)
            pb, pi, pj = db[pd], di[pd], aj[pa]
            order = np.lexsort((pj, pi, pb))  # the dense nonzero's (game, defender, intruder)
            pb, pi, pj = pb[order], pi[order], pj[order]
            d_xyz = dome_to_cartesian(self.defenders[pb, pi], self.radius)
            if self.vehicles is not None:
                d_xyz = self.vehicles.positions[pb, pi]
            a_xyz = np.concatenate([self.intruders[pb, pj], np.zeros((pb.size, 1))], axis=-1)
            dist = np.linalg.norm(d_xyz - a_xyz, axis=-1)
            hit = dist <= eps
            if hit.any():
                cb, ci, cj, cd = pb[hit], pi[hit], pj[hit], dist[hit]
                for k in np.argsort(cd, kind="stable"):
                    g, i, j = cb[k], ci[k], cj[k]
                    if self.defender_alive[g, i] and self.intruder_alive[g, j]:
                        self.defender_alive[g, i] = False
                        self.intruder_alive[g, j] = False
                        self.outcome[g, j] = CAPTURED
                        self.captured_by[g, j] = i
                        event[g] = True
        # 6. intrusions
        r = np.hypot(self.intruders[..., 0], self.intruders[..., 1])
        intruded = self.intruder_alive & live & (reached | (r <= self.radius * (1 + 1e-12)))
        self.intruder_alive &= ~intruded
        self.outcome[intruded] = INTRUDED
        event |= intruded.any(axis=1)

        self.steps += active
        self.time = np.where(active, self.steps * cfg.dt, self.time)
        self.clear_cache()
        return event

    def snapshot(self, targets: np.ndarray | None = None) -> Snapshot:
        """The current instant of game 0."""
        n = self.defenders.shape[1]
        return Snapshot(
            float(self.time[0]),
            self.defenders[0].copy(),
            self.intruders[0].copy(),
            self.defender_alive[0].copy(),
            self.intruder_alive[0].copy(),
            self.breaching[0].copy(),
            (targets[0].copy() if targets is not None else np.full(n, -1)),
            None if self.vehicles is None else self.vehicles.positions[0].copy(),
        )

    def result(self, history: list[Snapshot] | None = None) -> GameResult:
        """Outcome so far; intruders still alive are reported as unresolved."""
        outcome = np.where(self.outcome == ACTIVE, UNRESOLVED, self.outcome).astype(np.int8)
        return GameResult(
            captures=(outcome == CAPTURED).sum(1),
            intrusions=(outcome == INTRUDED).sum(1),
            unresolved=(outcome == UNRESOLVED).sum(1),
            steps=self.steps.copy(),
            time=self.time.copy(),
            outcome=outcome,
            captured_by=self.captured_by.copy(),
            defenders=self.defenders.copy(),
            intruders=self.intruders.copy(),
            radius=self.radius,
            history=history or [],
            tracking={
                "dynamics": self.config.defender_dynamics,
                **(point_summary() if self.vehicles is None else self.vehicles.summary()),
            },
        )


def row_mask(which: object, batch: int, what: str = "reset mask") -> np.ndarray:
    """``which`` as a ``(batch,)`` bool array: a boolean array or a list or tuple of real bools.

    Anything else is refused: a cast by truthiness would take ``[0, 1, 2]`` as games 1 and 2
    and NaN or ``"False"`` as true.
    """
    if isinstance(which, np.ndarray):
        fits = which.dtype == bool and which.shape == (batch,)
    elif isinstance(which, (list, tuple)):
        fits = len(which) == batch and all(isinstance(v, (bool, np.bool_)) for v in which)
    else:
        fits = False
    if not fits:
        raise PerimeterDefenseError(
            f"{what} must be a boolean array of length {batch} (one entry per game); "
            f"got {shorten(repr(which))}"
        )
    return np.array(which, dtype=bool)


def apply_overrides(config: GameConfig, overrides: dict[str, float]) -> GameConfig:
    """``config`` with the rules a scenario file fixes (capture radius, dt, speed ratio)."""
    changes: dict[str, Any] = {}
    if "capture_radius" in overrides:
        changes["capture_radius"] = overrides["capture_radius"]
    if "dt" in overrides:
        changes["dt"] = overrides["dt"]
    if "speed_ratio" in overrides:
        changes["intruder_speed"] = overrides["speed_ratio"] * config.defender_speed
    return replace(config, **changes)
