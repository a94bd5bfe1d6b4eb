"""What local information allows: the decentralised references against the expert and random.

Every policy plays the same seeded games at every size (``N:GAMES``; game ``t`` plays seed
``seed + t``), in this process, one policy at a time, through the evaluation API (a results
log per size under ``--out``, so a rerun resumes). A policy whose first game at a size takes
longer than ``--time-limit`` seconds plays no more games there, and the table says so. The
table gives each policy's fraction caught (mean ± standard error over games), its captures
over the expert's, its paired difference in captures per game against ``random`` (mean ±
standard error) and its seconds per game; the CSV holds the same rows. A second table looks
at each policy's first decision (t = 0) of the same games: the share of defenders that pursue
someone, the share of intruders pursued and, of those, the share pursued by two or more.

    NUMBA_NUM_THREADS=1 nice -n 10 python scripts/local_reference_study.py \\
        --sizes 40:10,200:5,1000:3 --seed 30000 --out runs/local-reference \\
        --markdown docs/results/local_reference.md --csv docs/results/local_reference.csv

``--policies`` takes any registered policy (``NAME+negotiate`` too) and the variants this
script registers (not the package): ``local-matching-sensed`` and
``component-matching-sensed``, the same references pooling every sensed intruder instead of
the candidates; ``local-matching-or-greedy`` and ``component-matching-or-greedy``, the
references where a defender left without a pair pursues greedy's pick (its lowest-payoff
K-hop candidate) instead of holding.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from perimeter_defense.experiments.evaluation import (
    EvaluationConfig,
    check_sweep_folder,
    evaluate,
    make_cells,
    run_cells,
    write_config,
)
from perimeter_defense.experiments.pursuit import pursuit_counts
from perimeter_defense.experiments.results import RESULTS_LOG
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.baselines import GreedyPolicy
from perimeter_defense.policies.local_matching import LocalMatchingPolicy
from perimeter_defense.policies.registry import POLICIES, make_policy, register_policy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.scenarios import sample_scenario

DEFAULT_POLICIES = ("local-matching", "component-matching", "expert", "random")
COLUMNS = (
    "policy",
    "team_size",
    "games",
    "fraction_caught",
    "se",
    "over_expert",
    "minus_random",
    "minus_random_se",
    "seconds_per_game",
    "note",
)


def local_matching_sensed() -> LocalMatchingPolicy:
    return LocalMatchingPolicy(intruders="sensed")


def component_matching_sensed() -> LocalMatchingPolicy:
    return LocalMatchingPolicy(scope="component", intruders="sensed")


class OrGreedy(Policy):
    """A reference whose defenders left without a pair pursue greedy's pick, not hold."""

    def __init__(self, scope: str) -> None:
        self.base = LocalMatchingPolicy(scope=scope)
        self.name = f"{self.base.name}-or-greedy"

    def act(self, game: Game) -> np.ndarray:
        targets = self.base.act(game)
        return np.where(targets >= 0, targets, GreedyPolicy().act(game))


def local_matching_or_greedy() -> Policy:
    return OrGreedy("khop")


def component_matching_or_greedy() -> Policy:
    return OrGreedy("component")


def register_variants() -> None:
    for name, factory in (
        ("local-matching-sensed", local_matching_sensed),
        ("component-matching-sensed", component_matching_sensed),
        ("local-matching-or-greedy", local_matching_or_greedy),
        ("component-matching-or-greedy", component_matching_or_greedy),
    ):
        if name not in POLICIES:
            register_policy(name, factory, replan_every=10)


def parse_sizes(text: str) -> list[tuple[int, int]]:
    return [tuple(int(v) for v in item.split(":")) for item in text.split(",")]  # type: ignore[misc]


def play(policy: str, n: int, games: int, seed: int, out: Path, limit: float) -> tuple[dict, str]:
    """Captures and seconds of each game (keyed by seed), and a note if the time limit cut it.

    The folder is the sweep of all ``games`` from the start (its ``config.json``), so a rerun
    resumes it; the first game is played alone first, to time it."""
    folder = out / f"n{n}" / policy
    config = EvaluationConfig(policies=(policy,), sizes=(n,), trials=games, seed=seed)
    folder.mkdir(parents=True, exist_ok=True)
    check_sweep_folder(config, folder)
    write_config(config, folder, backend="local", workers=1, address=None)
    first = run_cells(make_cells(config)[:1], folder / RESULTS_LOG, workers=1, progress=False)
    rows = first[0]
    note = ""
    if games > 1 and rows[0]["wall_clock"] > limit:
        note = f"1 game only: it took {rows[0]['wall_clock']:.0f} s (limit {limit:.0f} s)"
    elif games > 1:
        rows = evaluate(config, out=folder, workers=1, progress=False).rows
    played = {int(r["seed"]): (int(r["captures"]), float(r["wall_clock"])) for r in rows}
    print(f"{policy} N={n}: {len(played)} games, {note or 'done'}", flush=True)
    return played, note


def summarise(found: dict[str, dict], notes: dict[str, str], n: int) -> list[dict]:
    rows = []
    for policy, games in found.items():
        seeds = sorted(games)
        x = [games[s][0] / n for s in seeds]
        mean = sum(x) / len(x)
        sd = math.sqrt(sum((v - mean) ** 2 for v in x) / max(len(x) - 1, 1))
        row = {
            "policy": policy,
            "team_size": n,
            "games": len(seeds),
            "fraction_caught": mean,
            "se": sd / math.sqrt(len(x)),
            "over_expert": float("nan"),
            "minus_random": float("nan"),
            "minus_random_se": float("nan"),
            "seconds_per_game": sum(games[s][1] for s in seeds) / len(seeds),
            "note": notes[policy],
        }
        for other, key in (("expert", "over_expert"), ("random", "minus_random")):
            if other not in found:
                continue
            shared = [s for s in seeds if s in found[other]]
            if not shared:
                continue
            if key == "over_expert":
                total = sum(found[other][s][0] for s in shared)
                row[key] = sum(games[s][0] for s in shared) / max(total, 1)
            else:
                d = [games[s][0] - found[other][s][0] for s in shared]
                m = sum(d) / len(d)
                row[key] = m
                row["minus_random_se"] = math.sqrt(
                    sum((v - m) ** 2 for v in d) / max(len(d) - 1, 1) / len(d)
                )
        rows.append(row)
    return rows


def first_decisions(policy: str, n: int, games: int, seed: int) -> dict:
    """Shares of pursuing defenders, pursued intruders and duplicated pursuits at t = 0."""
    pursuing = pursued = duplicated = 0
    for s in range(seed, seed + games):
        game = Game(sample_scenario(n, seed=s))
        chooser = make_policy(policy)
        chooser.reset(game, np.random.default_rng(s))
        d, i, dup = pursuit_counts(chooser.act(game)[0], n)
        pursuing, pursued, duplicated = pursuing + d, pursued + i, duplicated + dup
    return {
        "policy": policy,
        "team_size": n,
        "games": games,
        "pursuing": pursuing / (n * games),
        "pursued": pursued / (n * games),
        "duplicated": duplicated / max(pursued, 1),
    }


def decisions_markdown(rows: list[dict]) -> str:
    lines = [
        "| policy | N | games | defenders pursuing | intruders pursued | pursued by 2+ |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['policy']} | {r['team_size']} | {r['games']} | {r['pursuing']:.3f} | "
            f"{r['pursued']:.3f} | {r['duplicated']:.3f} |"
        )
    return (
        "First decision of the same games (t = 0): shares of the defenders that pursue "
        "someone and of the intruders pursued, and the share of the pursued intruders that "
        "two or more defenders pursue.\n\n" + "\n".join(lines) + "\n"
    )


def markdown(rows: list[dict], command: str) -> str:
    lines = [
        "| policy | N | games | fraction caught | / expert | captures - random | s / game |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        diff = (
            f"{r['minus_random']:+.1f} ± {r['minus_random_se']:.1f}"
            if r["policy"] != "random" and not math.isnan(r["minus_random"])
            else "-"
        )
        ratio = "-" if math.isnan(r["over_expert"]) else f"{r['over_expert']:.3f}"
        note = f" ({r['note']})" if r["note"] else ""
        lines.append(
            f"| {r['policy']} | {r['team_size']} | {r['games']}{note} | "
            f"{r['fraction_caught']:.3f} ± {r['se']:.3f} | {ratio} | {diff} | "
            f"{r['seconds_per_game']:.1f} |"
        )
    head = (
        "Fraction caught: mean ± standard error over paired games; `/ expert`: captures over "
        "the expert's on the same games; `captures - random`: paired difference in captures "
        "per game (mean ± standard error); `s / game`: wall clock of one game, one process.\n\n"
        f"```bash\n{command}\n```\n"
    )
    return head + "\n" + "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=parse_sizes, default=parse_sizes("40:10,200:5,1000:3"))
    parser.add_argument("--policies", default=",".join(DEFAULT_POLICIES))
    parser.add_argument("--seed", type=int, default=30_000)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--time-limit", type=float, default=300.0)
    parser.add_argument("--markdown", type=Path, default=None)
    parser.add_argument("--csv", type=Path, default=None)
    args = parser.parse_args()
    register_variants()
    policies = [p for p in args.policies.split(",") if p]
    rows, decisions = [], []
    for n, games in args.sizes:
        found, notes = {}, {}
        for policy in policies:
            found[policy], notes[policy] = play(
                policy, n, games, args.seed, args.out, args.time_limit
            )
            decisions.append(first_decisions(policy, n, games, args.seed))
        rows += summarise(found, notes, n)
    command = "python " + " ".join(["scripts/local_reference_study.py", *sys.argv[1:]])
    text = markdown(rows, command) + "\n" + decisions_markdown(decisions)
    print(text)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
    if args.csv is not None:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
