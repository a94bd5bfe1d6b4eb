"""The paper's claims as a registry of small checks, each decided by the rows of our runs.

Each check takes the :class:`Evidence` of a reproduction and returns a :class:`Claim` marked
*holds*, *does not hold* or *not checked*, with the numbers that decide it: every estimate
carries a 95 % paired-bootstrap interval over games (:mod:`~perimeter_defense.experiments.stats`),
and a claim whose interval straddles its threshold is *not checked*, never *does not hold*.
Claims about "the GNN" are decided on ``gnn-paper`` (the paper's method) when the sweep has it,
with the project's ``gnn`` shown beside it; else on ``gnn``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from perimeter_defense.experiments.stats import (
    FAILS,
    HOLDS,
    UNDECIDED,
    Interval,
    combine,
    fractions_by_seed,
    mean_difference,
    paired_interval,
    ratio_of_totals,
    verdict,
)
from perimeter_defense.experiments.tables import SMALL_SCALE_MAX, accuracies
from perimeter_defense.policies.registry import paper_method, paper_policy, stands_in_for


@dataclass
class Claim:
    """One of the paper's claims and whether our runs bear it out."""

    text: str
    status: str
    """``holds``, ``does not hold`` or ``not checked``."""
    evidence: str


@dataclass
class Evidence:
    """What the checks read: the rows of each sweep and what could not run."""

    run_rows: dict[str, list[dict[str, Any]]]
    """``main`` (the sweep), ``radius``, ``demonstrations``, ``sensed`` rows."""
    unavailable: dict[str, str] = field(default_factory=dict)
    """Policies that could not be played, with the reason."""
    expert_step: tuple[int, float, int] | None = None
    """``(N, seconds, assigned)`` of one expert planning step."""

    def __post_init__(self) -> None:
        self.main = self.run_rows.get("main", [])
        main = self.main
        self.frac = (
            {(a.policy, a.team_size): a.fraction_mean for a in accuracies(main)} if main else {}
        )
        self.policies = {r["policy"] for r in main}
        self.sizes = sorted({int(r["team_size"]) for r in main})
        self.small = [n for n in self.sizes if n <= SMALL_SCALE_MAX]
        self.large = [n for n in self.sizes if n > SMALL_SCALE_MAX]
        # the policies that fill the paper's rows (the registry says which is which)
        self.subject = paper_policy("gnn", self.policies)
        self.mlp = paper_policy("mlp", self.policies)
        self.expert = paper_policy("expert", self.policies)
        self.greedy = paper_policy("greedy", self.policies)
        self.random = paper_policy("random", self.policies)

    def games(self, policy: str, n: int) -> dict[Any, float]:
        """Fraction caught of each game of ``policy`` at team size ``n``, keyed by seed."""
        return fractions_by_seed(self.main, policy=policy, team_size=n)

    def beside(self) -> str:
        """The project's gnn beside the paper's method, when both were played."""
        own = [p for p in sorted(self.policies) if stands_in_for(p) == "gnn"]
        if paper_method(self.subject) != "gnn" or not own:
            return ""
        return f" ({self.subject} is the paper's method; {own[0]} shown beside)"

    def missing(self, *names: str) -> str | None:
        """Why a claim needing ``names`` cannot be checked, or ``None`` if all were played."""
        gone = [n for n in names if n not in self.policies]
        if not gone:
            return None
        return "; ".join(
            f"{n} "
            + ("not available (see Not run)" if n in self.unavailable else "not in the sweep")
            for n in gone
        )


#: The checks, in the order the report lists them.
CLAIMS: list[Callable[[Evidence], Claim]] = []


def register_claim(check: Callable[[Evidence], Claim]) -> Callable[[Evidence], Claim]:
    """Add a check to :data:`CLAIMS`."""
    CLAIMS.append(check)
    return check


def check_claims(
    run_rows: dict[str, list[dict[str, Any]]],
    unavailable: dict[str, str],
    expert_step: tuple[int, float, int] | None = None,
) -> list[Claim]:
    """Every registered claim, decided by our rows (see :class:`Evidence` for the arguments)."""
    evidence = Evidence(run_rows, unavailable, expert_step)
    return [check(evidence) for check in CLAIMS]


def _fmt(values: dict[Any, Interval | None]) -> str:
    def key(k: Any) -> str:
        return f"{k:.3g}" if isinstance(k, float) else str(k)

    return ", ".join(f"{key(k)}: {v}" for k, v in values.items() if v is not None)


def _by(rows: list[dict[str, Any]], field: str, value: Any) -> dict[Any, float]:
    """Fraction caught per game (keyed by team size and seed) of the rows with ``field`` =
    ``value``: the studies play every setting on the same seeds, so games pair up."""
    out: dict[Any, float] = {}
    for r in rows:
        if r[field] == value:
            m = int(r.get("n_intruders") or r["team_size"])
            out[(r["team_size"], r["seed"])] = int(r["captures"]) / max(m, 1)
    return out


def _mean(x: Any, _: Any) -> float:
    return float(x.mean())


def _sizes_note(decided: list[str]) -> str:
    return "" if UNDECIDED not in decided else "; too few games decide some sizes"


@register_claim
def close_to_expert(e: Evidence) -> Claim:
    """The GNN is close to the expert at small N."""
    g = e.subject
    text = f"{g} is close to the expert at small N (0.80-0.95 of its captures)"
    why = e.missing(g, e.expert)
    if why or not e.small:
        return Claim(text, UNDECIDED, why or "no small team sizes in the sweep")
    ratios = {
        n: paired_interval(e.games(g, n), e.games(e.expert, n), ratio_of_totals) for n in e.small
    }
    verdicts = [verdict(r, 0.80) for r in ratios.values()]
    status = combine(verdicts)
    return Claim(
        text,
        status,
        f"{g} / expert captures by N: {_fmt(ratios)} (holds if the interval is above 0.80 at"
        f" every N <= 10; paper 0.80-0.95){_sizes_note(verdicts)}{e.beside()}",
    )


@register_claim
def beats_baselines(e: Evidence) -> Claim:
    """The GNN beats greedy, random and mlp at every N."""
    g = e.subject
    text = f"{g} beats greedy, random and {e.mlp} at every N"
    why = e.missing(g, e.greedy, e.random, e.mlp)
    present = [p for p in (e.greedy, e.random, e.mlp) if p in e.policies]
    if g not in e.policies or not present:
        return Claim(text, UNDECIDED, why or "")
    parts, verdicts = [], []
    for other in present:
        ratios = {
            n: paired_interval(e.games(g, n), e.games(other, n), ratio_of_totals) for n in e.sizes
        }
        verdicts += [verdict(r, 1.0) for r in ratios.values()]
        parts.append(f"{g} / {other}: {_fmt(ratios)}")
    status = combine(verdicts)
    # with a baseline missing, one loss still refutes the claim; wins alone cannot confirm it
    if why and status == HOLDS:
        status = UNDECIDED
    return Claim(
        text,
        status,
        "; ".join(parts) + (f" ({why})" if why else "") + _sizes_note(verdicts) + e.beside(),
    )


@register_claim
def flat_over_team_size(e: Evidence) -> Claim:
    """The GNN stays flat over N."""
    g = e.subject
    text = f"{g}'s fraction caught stays flat as N grows (trained at N = 10)"
    why = e.missing(g)
    if why or (g, 10) not in e.frac or not e.large:
        return Claim(text, UNDECIDED, why or "needs N = 10 and N > 10 in the sweep")
    base = e.games(g, 10)
    gaps = {n: paired_interval(e.games(g, n), base, mean_difference) for n in e.large}
    verdicts = []
    for gap in gaps.values():
        if gap is None:
            verdicts.append(UNDECIDED)
        elif -0.10 < gap.low and gap.high < 0.10:
            verdicts.append(HOLDS)
        elif gap.low > 0.10 or gap.high < -0.10:
            verdicts.append(FAILS)
        else:
            verdicts.append(UNDECIDED)
    return Claim(
        text,
        combine(verdicts),
        f"at N = 10: {e.frac[(g, 10)]:.2f}; change from N = 10 by N: {_fmt(gaps)} (holds if"
        f" within +-0.10; paper 0.63 vs 0.53-0.59){_sizes_note(verdicts)}{e.beside()}",
    )


@register_claim
def mlp_below_random(e: Evidence) -> Claim:
    """mlp falls below random past N = 40."""
    m = e.mlp
    text = f"{m} falls below random past N = 40"
    why = e.missing(m, e.random)
    beyond = [n for n in e.sizes if n > 40 and (m, n) in e.frac and (e.random, n) in e.frac]
    if why or not beyond:
        return Claim(text, UNDECIDED, why or "no N > 40 in the sweep")
    gaps = {
        n: paired_interval(e.games(m, n), e.games(e.random, n), mean_difference) for n in beyond
    }
    verdicts = [verdict(d, 0.0, above=False) for d in gaps.values()]
    return Claim(
        text,
        combine(verdicts),
        ", ".join(
            f"N = {n}: {m} {e.frac[(m, n)]:.2f} vs random {e.frac[('random', n)]:.2f}"
            f" (difference {gaps[n]})"
            for n in beyond
        )
        + _sizes_note(verdicts),
    )


def _endpoints_claim(text: str, rows: list[dict[str, Any]], field: str, label: str) -> Claim:
    """More of ``field`` helps: the largest setting beats the smallest, paired by game."""
    values = sorted({r[field] for r in rows})
    means = {v: paired_interval(_by(rows, field, v), None, _mean) for v in values}
    gap = paired_interval(
        _by(rows, field, values[-1]), _by(rows, field, values[0]), mean_difference
    )
    return Claim(
        text,
        verdict(gap, 0.0),
        f"mean fraction caught by {label}: {_fmt(means)}; largest minus smallest {gap}"
        " (holds if that interval is above 0)",
    )


@register_claim
def more_demonstrations_help(e: Evidence) -> Claim:
    """More demonstrations help."""
    text = "more demonstrations help"
    rows = e.run_rows.get("demonstrations", [])
    if not rows:
        return Claim(text, UNDECIDED, "the sample-efficiency study did not run")
    return _endpoints_claim(text, rows, "demonstrations", "training states")


@register_claim
def larger_radius(e: Evidence) -> Claim:
    """A larger radius drives captures to zero."""
    rows = e.run_rows.get("radius", [])
    fixed = sorted({int(r["team_size"]) for r in rows}) or [40]
    text = f"a larger radius at fixed N = {', '.join(map(str, fixed))} drives captures to zero"
    if not rows:
        return Claim(text, UNDECIDED, "the radius sweep did not run")
    played = sorted({r["policy"] for r in rows})
    # the first played of the paper's GNN and the project's (sorted: the project's first)
    judged = [p for p in played if "gnn" in (paper_method(p), stands_in_for(p))][:1] or played
    parts, verdicts = [], []
    for policy in played:
        mine = [r for r in rows if r["policy"] == policy]
        radii = sorted({r["radius"] for r in mine})
        means = {v: paired_interval(_by(mine, "radius", v), None, _mean) for v in radii}
        if policy in judged:
            verdicts.append(verdict(means[radii[-1]], 0.05, above=False))
        parts.append(f"{policy} by R: {_fmt(means)}")
    return Claim(
        text,
        combine(verdicts),
        "; ".join(parts) + " (holds if the largest R's interval is below 0.05)",
    )


@register_claim
def more_sensed_help(e: Evidence) -> Claim:
    """More sensed intruders help."""
    text = "more sensed intruders (N_A^f) help"
    rows = e.run_rows.get("sensed", [])
    if not rows:
        return Claim(text, UNDECIDED, "the intruders-sensed study did not run")
    return _endpoints_claim(text, rows, "n_intruder_features", "N_A^f")


#: The team size the expert claim is about.
EXPERT_CLAIM_SIZE = 1000


@register_claim
def expert_scales(e: Evidence) -> Claim:
    """A linear-assignment expert runs at N = 1000."""
    text = (
        f"a linear-assignment expert runs at N = {EXPERT_CLAIM_SIZE}"
        " (the paper's stopped at N = 10)"
    )
    if e.expert_step is None:
        return Claim(text, UNDECIDED, "not timed")
    n, seconds, assigned = e.expert_step
    big = max((n_ for n_ in e.sizes if (e.expert, n_) in e.frac), default=None)
    evidence = (
        f"one expert planning step at N = {n}: {seconds:.2f} s, {assigned} defenders assigned"
        + (f"; whole games played up to N = {big} in the sweep" if big else "")
    )
    if n < EXPERT_CLAIM_SIZE:
        return Claim(
            text,
            UNDECIDED,
            evidence + f"; a claim about N = {EXPERT_CLAIM_SIZE} needs N = {EXPERT_CLAIM_SIZE}",
        )
    return Claim(text, HOLDS if seconds < 10.0 else FAILS, evidence)
