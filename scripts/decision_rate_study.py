"""Decision-rate study of gnn: captures on paired seeds under several decision schedules.

Each schedule is ``(policy, replan_every, policy options)``: ``gnn r1`` runs the network at
every step (100 Hz at dt = 0.01); ``gnn r10 d10`` runs it every 10 steps (10 Hz, the
default), and at an event in between each defender takes its best surviving candidate of the
last logits; ``gnn r10 d1`` runs the network again at every event. Every schedule plays the
same seeded games; the paired differences against ``gnn r1`` are what the table reports.

    python scripts/decision_rate_study.py --sizes 10:30,40:20,100:20 \\
        --out docs/results/decision-rate.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

SCHEDULES = {
    "gnn r1": ("gnn", 1, {"decide_every": 1}),
    "gnn r10 d10": ("gnn", 10, {"decide_every": 10}),
    "gnn r5 d5": ("gnn", 5, {"decide_every": 5}),
    "gnn r10 d1": ("gnn", 10, {"decide_every": 1}),
    "expert r10": ("expert", 10, {}),
    "random r1": ("random", 1, {}),
}
SEED = 70_000  # apart from the evaluation (0..) and training (1,000,000..) seeds


def play_schedules(n: int, games: int, schedules: list[str]) -> list[dict]:
    """One row per (schedule, seed): captures, steps and wall seconds."""
    import numba
    import torch

    from perimeter_defense.policies.registry import make_policy
    from perimeter_defense.policies.rollout import play
    from perimeter_defense.sim.game import GameConfig
    from perimeter_defense.sim.scenarios import sample_scenario

    numba.set_num_threads(1)
    torch.set_num_threads(1)
    rows = []
    for seed in range(SEED, SEED + games):
        scenario = sample_scenario(n, seed=seed)
        for name in schedules:
            policy, every, options = SCHEDULES[name]
            start = time.perf_counter()
            result = play(scenario, make_policy(policy, **options), GameConfig(replan_every=every))
            rows.append(
                {
                    "schedule": name,
                    "n": n,
                    "seed": seed,
                    "captures": int(result.captures[0]),
                    "steps": int(result.steps[0]),
                    "wall": time.perf_counter() - start,
                }
            )
    return rows


def summarise(rows: list[dict], baseline: str = "gnn r1") -> list[dict]:
    """Mean captures and the paired difference against ``baseline`` (mean, standard error)."""
    out = []
    for n in sorted({r["n"] for r in rows}):
        at = [r for r in rows if r["n"] == n]
        base = {r["seed"]: r for r in at if r["schedule"] == baseline}
        for name in dict.fromkeys(r["schedule"] for r in at):
            mine = {r["seed"]: r for r in at if r["schedule"] == name}
            seeds = sorted(set(mine) & set(base))
            diff = [mine[s]["captures"] - base[s]["captures"] for s in seeds]
            mean = sum(diff) / len(diff)
            var = sum((d - mean) ** 2 for d in diff) / (len(diff) - 1) if len(diff) > 1 else 0.0
            out.append(
                {
                    "n": n,
                    "schedule": name,
                    "games": len(seeds),
                    "captures": sum(mine[s]["captures"] for s in seeds) / len(seeds),
                    "paired_difference": mean,
                    "standard_error": math.sqrt(var / len(diff)) if diff else float("nan"),
                    "wall_s": sum(mine[s]["wall"] for s in seeds) / len(seeds),
                }
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10:30,40:20,100:20", help="N:games,...")
    parser.add_argument("--schedules", default=",".join(SCHEDULES), help="comma-separated")
    parser.add_argument("--out", type=Path, required=True, help="JSON file of rows and summary")
    args = parser.parse_args()
    schedules = args.schedules.split(",")
    rows: list[dict] = []
    for item in args.sizes.split(","):
        n, games = (int(x) for x in item.split(":"))
        rows += play_schedules(n, games, schedules)
    summary = summarise(rows)
    args.out.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1) + "\n")
    for s in summary:
        print(
            f"N = {s['n']:4d} {s['schedule']:12s} {s['games']:3d} games: {s['captures']:7.2f}"
            f" caught, {s['paired_difference']:+.2f} ± {s['standard_error']:.2f} vs gnn r1,"
            f" {s['wall_s']:.1f} s a game"
        )


if __name__ == "__main__":
    main()
