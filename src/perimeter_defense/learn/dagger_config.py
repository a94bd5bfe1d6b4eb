"""The DAgger recipe of the coordination policies ``gnn`` and ``mlp`` as one checked value.

Importing this module (and :mod:`.coordination_inputs`) does not import PyTorch, so the
command line can read the defaults and bounds of every option from :class:`DaggerConfig`
without paying for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

from perimeter_defense.errors import PerimeterDefenseError, check_number
from perimeter_defense.learn.coordination_inputs import EXPERT_SEES, LENGTHS
from perimeter_defense.sim.perception import CANDIDATE_ORDERS
from perimeter_defense.sim.rules import Rules

if TYPE_CHECKING:
    from perimeter_defense.learn.coordination import CoordConfig

#: Seeds of the recorded games start here, far from the evaluation seeds (0.., 10000..).
TRAIN_SEED_BASE = 1_000_000
#: Largest team size and number of games per round one entry of ``sizes`` may ask for: a
#: round keeps every state of its games in memory.
MAX_TEAM_SIZE = 10_000
MAX_GAMES = 100_000
#: Most DAgger rounds and epochs per round: every round is a file and a network on disk, and
#: a count past these is a typo, not a plan (a billion rounds would be named before any work).
MAX_ROUNDS = 1_000
MAX_EPOCHS = 10_000
#: Largest record interval of one entry of ``sizes`` (steps).
MAX_RECORD_EVERY = 1_000_000
#: Most rounds of defender messages (each one hop).
MAX_DEFENDER_ROUNDS = 16
#: Ways to hold out validation states (``coordination_training.split``'s ``by``).
VALIDATION_SPLITS = ("states", "games")
#: Fields added after release 0.3.0, with the value that means "as 0.3.0 did": a recipe
#: records them only when set otherwise, so earlier recipes keep their checksums.
LATER_FIELDS = {
    "wide_view": False,
    "defender_rounds": 0,
    "label_temperature": 0.0,
    "aim_weight": 0.0,
    "validation": "states",
    "calibrated_sizes": (),
    "label_window": 2.0,
    "candidates": "distance",
    "rollout_temperature": 0.0,
    "coverage_weight": 0.0,
    "coverage_temperature": 0.25,
}
#: Seeds of the calibrated games lie this far from the recipe's own.
CALIBRATED_SEED_OFFSET = 500_000


@dataclass(frozen=True)
class GameGroup:
    """The games of one team size under one set of rules, recorded each round."""

    key: int | str
    """The group's name in round files and logs: ``N`` under the recipe's rules, ``"cN"``
    under the calibrated preset's scenario."""
    n: int
    games: int
    every: int
    rules: Rules


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger training of a coordination network (Ross, Gordon, Bagnell 2011).

    Round 0 records states of games the expert plays; round ``r >= 1`` records states of
    games the round ``r - 1`` network plays; every state is labelled by the expert and each
    round's network is trained on the states of all rounds so far.
    """

    rounds: int = 3
    """DAgger rounds after the expert's round 0."""
    sizes: tuple[tuple[int, ...], ...] = ((10, 48), (20, 24), (40, 12), (100, 4))
    """Team sizes N and the games played at each per round, as (N, games) pairs, or
    (N, games, every) to keep one state every ``every`` steps at that size."""
    record_every: int = 10
    """Keep one state every this many steps of each game (where ``sizes`` names none)."""
    max_states: int | None = None
    """Keep at most this many states per team size and round (None: all)."""
    epochs: int = 8
    """Epochs of round 0, and of every round without warm start."""
    epochs_later: int = 4
    """Epochs of each round after round 0 under warm start."""
    epochs_last: int | None = None
    """Epochs of the last round when it is not round 0 (None: as the other rounds)."""
    warm_start: bool = False
    """Start each round from the previous round's network instead of fresh weights."""
    lr: float = 3e-3
    """Initial learning rate, cosine-annealed to 2 % of it over each round."""
    hidden: int = 48
    """Width of the network's hidden layers."""
    message: int = 32
    """Width of the messages between neighbours."""
    rounds_mp: int = 3
    """Message-passing rounds of the network (each one hop; at most K keeps it K-local)."""
    sigma: float = 0.02
    """Width of the kernel matching candidates by ground position, over R."""
    use_messages: bool = True
    """Pass messages between neighbours (False: the ``mlp`` policy)."""
    seed: int = 0
    """Seed of the games, the initial weights and the batch order."""
    expert_sees: str = "all"
    """Who labels: all (the full matching), candidates (each defender matched among its own),
    heading (the full matching, outside targets as the candidate heading the same way) or
    window (as heading, the matching restricted to ``label_window`` metres of arc)."""
    rollout_hold: bool = False
    """Let the network's hold logit win in its own rollouts."""
    round0_previous: bool = True
    """Give round 0's states (the expert's games) the previous-target input."""
    lengths: str = "metres"
    """Units of the network's input lengths: metres (the same local picture at every N) or
    radius (over R, release 0.2.0's)."""
    breaching_feature: bool = True
    """Describe each candidate also by its pair's breaching point (where pursuing it leads)."""
    keep_bonus: float = 0.0
    """Seconds of payoff by which the labelling expert prefers each defender's current target
    (0: none): labels then keep a pursuit unless the matching gains more than that."""
    rollout_replan_every: int = 1
    """The network decides every this many steps (and at every event) in its own games:
    the rate it is played at, 10 for ``gnn``."""
    rules: Rules = Rules()
    """Game rules, perception and scenario family of the recorded games."""
    wide_view: bool = False
    """Give the network the wide view: a histogram of every intruder each defender senses
    around the perimeter (:mod:`.wide_view`), beside its ten candidates."""
    defender_rounds: int = 0
    """Rounds of learned defender-to-defender messages on every edge (each one hop)."""
    label_temperature: float = 0.0
    """Soft heading labels: softmax over the candidates of minus the distance (metres) of
    each one's breaching point to the expert target's, over this temperature (0: hard)."""
    aim_weight: float = 0.0
    """Weight of the regression of the arc to the expert target's breaching point (0: none)."""
    validation: str = "states"
    """Hold out random states (``states``) or whole games (``games``) for validation."""
    label_window: float = 2.0
    """Under ``expert_sees="window"``: the arc (metres) along the perimeter around each
    defender's azimuth within which the labelling expert may give it a target."""
    calibrated_sizes: tuple[tuple[int, ...], ...] = ()
    """Team sizes (as ``sizes``) also played under the calibrated preset's scenario
    (intruders on the annulus, :mod:`~perimeter_defense.sim.presets`), so that one network
    learns both presets' games."""
    candidates: str = "distance"
    """How each defender picks its candidates among what it senses: its nearest (paper
    section 3.2) or its nearest in azimuth (:data:`~perimeter_defense.sim.perception.
    CANDIDATE_ORDERS`)."""
    rollout_temperature: float = 0.0
    """The network's own games act by a sample of its softmax at this temperature, each
    defender's noise fixed for the game (0: the argmax; ``gnn-sampled`` plays at
    :data:`~perimeter_defense.policies.registry.SAMPLING_TEMPERATURE`), so that the states
    labelled are those of the policy that is played."""
    coverage_weight: float = 0.0
    """Weight of the team's coverage loss (0: none): minus the log of the chance that some
    defender takes each intruder the expert's labels give a defender, with every defender
    acting by a sample of its softmax at ``coverage_temperature``
    (:func:`~perimeter_defense.learn.coordination_training.coverage_loss`)."""
    coverage_temperature: float = 0.25
    """Temperature of the softmax the coverage loss samples (``gnn-sampled`` plays at 0.25)."""

    def __post_init__(self) -> None:
        for name in ("rounds", "seed"):
            _check_int(name, getattr(self, name), 0)
        for name, top in (
            ("rounds", MAX_ROUNDS),
            ("epochs", MAX_EPOCHS),
            ("epochs_later", MAX_EPOCHS),
            ("epochs_last", MAX_EPOCHS),
        ):
            value = getattr(self, name)
            if isinstance(value, int) and value > top:
                raise PerimeterDefenseError(f"{name} must be at most {top}; got {value!r}")
        for name in (
            "record_every",
            "epochs",
            "epochs_later",
            "hidden",
            "message",
            "rollout_replan_every",
        ):
            _check_int(name, getattr(self, name), 1)
        _check_int("rounds_mp", self.rounds_mp, 0)
        for name in ("max_states", "epochs_last"):
            if getattr(self, name) is not None:
                _check_int(name, getattr(self, name), 1)
        if (
            not isinstance(self.keep_bonus, int | float)
            or isinstance(self.keep_bonus, bool)
            or not math.isfinite(self.keep_bonus)
            or not 0 <= self.keep_bonus <= 100
        ):
            raise PerimeterDefenseError(
                f"keep_bonus must be a number in [0, 100] seconds; got {self.keep_bonus!r}"
            )
        check_number("rollout_temperature", self.rollout_temperature)
        check_number("coverage_temperature", self.coverage_temperature, positive=True)
        for name in ("lr", "sigma"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise PerimeterDefenseError(
                    f"{name} must be a positive finite number; got {value!r}"
                )
        if self.expert_sees not in EXPERT_SEES:
            raise PerimeterDefenseError(
                f"expert_sees must be one of {', '.join(EXPERT_SEES)}; got {self.expert_sees!r}"
            )
        check_sizes(self.sizes)
        if self.calibrated_sizes != ():
            check_sizes(self.calibrated_sizes)
        _check_int("defender_rounds", self.defender_rounds, 0)
        if self.defender_rounds > MAX_DEFENDER_ROUNDS:
            raise PerimeterDefenseError(
                f"defender_rounds must be at most {MAX_DEFENDER_ROUNDS};"
                f" got {self.defender_rounds!r}"
            )
        if (
            not isinstance(self.label_window, int | float)
            or isinstance(self.label_window, bool)
            or not 0 < self.label_window <= 1000
        ):
            raise PerimeterDefenseError(
                f"label_window must be a number of metres in (0, 1000]; got {self.label_window!r}"
            )
        for name, ceiling in (
            ("label_temperature", 100.0),
            ("aim_weight", 100.0),
            ("coverage_weight", 100.0),
        ):
            value = getattr(self, name)
            if (
                not isinstance(value, int | float)
                or isinstance(value, bool)
                or not math.isfinite(value)
                or not 0 <= value <= ceiling
            ):
                raise PerimeterDefenseError(
                    f"{name} must be a number in [0, {ceiling:g}]; got {value!r}"
                )
        if self.validation not in VALIDATION_SPLITS:
            raise PerimeterDefenseError(
                f"validation must be one of {', '.join(VALIDATION_SPLITS)}; got {self.validation!r}"
            )
        if self.lengths not in LENGTHS:
            raise PerimeterDefenseError(
                f"lengths must be one of {', '.join(LENGTHS)}; got {self.lengths!r}"
            )
        if self.candidates not in CANDIDATE_ORDERS:
            raise PerimeterDefenseError(
                f"candidates must be one of {', '.join(CANDIDATE_ORDERS)}; got {self.candidates!r}"
            )

    def game_seed(self, r: int, n: int | str) -> int:
        """Seed of the first game of group ``n`` (a team size, or ``"cN"``) in round ``r``
        (game ``k``: seed + k)."""
        if isinstance(n, str):
            return CALIBRATED_SEED_OFFSET + self.game_seed(r, int(n[1:]))
        return TRAIN_SEED_BASE + 10_000 * r + 100 * n + self.seed * 1_000_000

    def every(self, n: int | str) -> int:
        """Steps between two kept states in group ``n`` (a team size, or ``"cN"``)."""
        sizes = self.sizes if isinstance(n, int) else self.calibrated_sizes
        size = n if isinstance(n, int) else int(n[1:])
        for pair in sizes:
            if pair[0] == size and len(pair) == 3:
                return pair[2]
        return self.record_every

    def groups(self) -> list[GameGroup]:
        """The game groups of every round: ``sizes`` under the recipe's rules, then
        ``calibrated_sizes`` under the calibrated preset's scenario."""
        out = [GameGroup(n, n, games, self.every(n), self.rules) for n, games, *_ in self.sizes]
        if self.calibrated_sizes:
            calibrated = replace(self.rules, scenario=Rules.from_options("calibrated").scenario)
            for n, games, *_ in self.calibrated_sizes:
                key = f"c{n}"
                out.append(GameGroup(key, n, games, self.every(key), calibrated))
        return out

    @property
    def n_candidates(self) -> int:
        """``N_A^f`` of the recorded states and of the network."""
        return self.rules.perception.n_intruder_features

    def round_epochs(self, r: int) -> int:
        """Epochs of round ``r``."""
        if r > 0 and r == self.rounds and self.epochs_last is not None:
            return self.epochs_last  # a longer cosine schedule for the exported round
        return self.epochs_later if (r > 0 and self.warm_start) else self.epochs

    def network(self) -> CoordConfig:
        """The network's configuration (checked against its bounds)."""
        from perimeter_defense.learn.coordination import CoordConfig

        return CoordConfig(
            n_candidates=self.n_candidates,
            hidden=self.hidden,
            message=self.message,
            rounds=self.rounds_mp,
            sigma=self.sigma,
            use_messages=self.use_messages,
            lengths=self.lengths,
            breaching_feature=self.breaching_feature,
            wide=self.wide_view,
            defender_rounds=self.defender_rounds,
            aim_head=self.aim_weight > 0,
            candidates=self.candidates,
        )

    def to_json(self) -> dict[str, Any]:
        """The recipe as a JSON-ready dict (the rules as their stages)."""
        data = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name != "rules"
            and not (f.name in LATER_FIELDS and getattr(self, f.name) == LATER_FIELDS[f.name])
        }
        data["sizes"] = format_sizes(self.sizes)
        if "calibrated_sizes" in data:
            data["calibrated_sizes"] = format_sizes(self.calibrated_sizes)
        data["rules"] = self.rules.to_json()
        return data


def _check_int(name: str, value: Any, low: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        kind = "positive" if low == 1 else "non-negative"
        raise PerimeterDefenseError(f"{name} must be a {kind} integer; got {value!r}")


def check_sizes(sizes: Any) -> None:
    """Raise unless ``sizes`` is a non-empty tuple of distinct ``(N, games)`` or
    ``(N, games, every)`` entries in bounds."""
    if not isinstance(sizes, tuple) or not sizes:
        raise PerimeterDefenseError(f"sizes must be a non-empty tuple of (N, games); got {sizes!r}")
    seen: set[int] = set()
    for pair in sizes:
        if not (isinstance(pair, tuple) and len(pair) in (2, 3)):
            raise PerimeterDefenseError(f"sizes must hold (N, games) pairs; got {pair!r}")
        n, games = pair[:2]
        limits = [("team size", n, MAX_TEAM_SIZE), ("games", games, MAX_GAMES)]
        if len(pair) == 3:
            limits.append(("record interval", pair[2], MAX_RECORD_EVERY))
        text = ":".join(map(str, pair))
        for what, value, top in limits:
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= top:
                raise PerimeterDefenseError(
                    f"{what} of {text} must be an integer in [1, {top}]; got {value!r}"
                )
        if n in seen:
            raise PerimeterDefenseError(f"team size {n} is given twice in sizes")
        seen.add(n)


def parse_sizes(text: str) -> tuple[tuple[int, ...], ...]:
    """``"10:48,1000:1:200"`` -> ``((10, 48), (1000, 1, 200))`` (team size: games per round,
    and optionally the steps between two kept states at that size).

    Raises:
        PerimeterDefenseError: an item that is not ``N:GAMES[:EVERY]`` with integers in bounds.
    """
    pairs = []
    for part in text.split(","):
        items = part.strip().split(":")
        if len(items) not in (2, 3) or not all(item.strip() for item in items):
            raise PerimeterDefenseError(
                f"expected N:GAMES or N:GAMES:EVERY items such as 10:48,1000:1:200; "
                f"got {part.strip()!r}"
            )
        try:
            pairs.append(tuple(int(item) for item in items))
        except ValueError:
            raise PerimeterDefenseError(
                f"expected integers in N:GAMES[:EVERY]; got {part.strip()!r}"
            ) from None
    sizes = tuple(pairs)
    check_sizes(sizes)
    return sizes


def format_sizes(sizes: tuple[tuple[int, ...], ...]) -> str:
    """The inverse of :func:`parse_sizes`."""
    return ",".join(":".join(map(str, pair)) for pair in sizes)
