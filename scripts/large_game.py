"""One whole N-vs-N game of one policy, timed, with its progress and peak memory.

    python scripts/large_game.py --policy gnn --size 10000 --seed 0 --json runs/game-10000.json

plays the seeded game at the policy's registry decision rate on one core (the loop of
``sim/loop.py``), prints a line every ``--every`` steps (simulated time, wall clock, captures,
intrusions, intruders left, peak resident memory) and at the end the totals; ``--json``
also writes them, with the progress lines.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from perimeter_defense.experiments.evaluation import warm_up
from perimeter_defense.policies.registry import make_policy, policy_spec
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED
from perimeter_defense.sim.scenarios import sample_scenario


def peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="gnn")
    parser.add_argument("--size", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=1000, help="steps between progress lines")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    warm_up()
    spec = policy_spec(args.policy)
    policy = make_policy(args.policy)
    game = Game(
        sample_scenario(args.size, seed=args.seed), GameConfig(replan_every=spec.replan_every)
    )
    policy.reset(game, np.random.default_rng(args.seed))
    start = time.perf_counter()
    progress: list[dict] = []

    def line(game: Game) -> dict:
        return {
            "step": int(game.steps[0]),
            "time_s": round(float(game.time[0]), 2),
            "wall_s": round(time.perf_counter() - start, 1),
            "captures": int((game.outcome == CAPTURED).sum()),
            "intrusions": int((game.outcome == INTRUDED).sum()),
            "intruders_left": int(game.intruder_alive.sum()),
            "peak_gb": round(peak_gb(), 2),
        }

    def moved(game: Game) -> None:
        if int(game.steps[0]) % args.every == 0:
            progress.append(line(game))
            print(" ".join(f"{k} {v}" for k, v in progress[-1].items()), flush=True)

    run(game, policy, spec.replan_every, on_moved=moved)
    total = {"policy": args.policy, "size": args.size, "seed": args.seed, **line(game)}
    print("whole game: " + " ".join(f"{k} {v}" for k, v in total.items()), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({**total, "progress": progress}, f, indent=1)


if __name__ == "__main__":
    main()
