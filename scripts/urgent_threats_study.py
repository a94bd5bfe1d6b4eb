"""Whether a policy chases the intruders closest to the perimeter, and which intruders get in.

    python scripts/urgent_threats_study.py --size 1000 --steps 1500 --seed 30000 \
        --policy gnn --policy gnn=runs/gnn-azimuth/model-round1.pt

plays one game per policy (``NAME`` or ``gnn=CHECKPOINT``) on the same scenario for
``--steps`` steps and prints, per policy: the intrusions so far and the median starting
distance to the perimeter of those intruders; at each decision (every 10 steps) the share of
the ``--urgent`` intruders nearest the perimeter that no defender targets; the share of
targets shared by several defenders; and how often a defender switches target between
decisions.
"""

from __future__ import annotations

import argparse

import numpy as np

from perimeter_defense.policies.registry import make_policy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.outcome import INTRUDED
from perimeter_defense.sim.scenarios import sample_scenario


def build(spec: str):
    name, _, checkpoint = spec.partition("=")
    return make_policy(name, **({"checkpoint": checkpoint} if checkpoint else {}))


def study(spec: str, size: int, steps: int, seed: int, urgent: int, every: int = 10) -> dict:
    scenario = sample_scenario(size, seed=seed)
    start = np.hypot(*scenario.intruders[0].T) - scenario.radius
    game = Game(scenario)
    policy = build(spec)
    policy.reset(game, np.random.default_rng(seed))
    unchased, shared, switches = [], [], []
    previous = None
    for t in range(steps):
        if game.done.all():
            break
        if t % every == 0:
            targets = policy.act(game)
            mine = targets[0][game.defender_alive[0]]
            chased = mine[mine >= 0]
            distance = np.hypot(*game.intruders[0].T) - game.radius
            near = np.argsort(np.where(game.intruder_alive[0], distance, np.inf))
            near = near[: min(urgent, int(game.intruder_alive[0].sum()))]
            counts = np.bincount(chased, minlength=game.intruders.shape[1])
            if near.size:
                unchased.append(float(np.mean(counts[near] == 0)))
            if chased.size:
                shared.append(1 - np.unique(chased).size / chased.size)
            if previous is not None:
                kept = game.defender_alive[0] & (previous >= 0)
                if kept.any():
                    switches.append(float(np.mean(targets[0][kept] != previous[kept])))
            previous = targets[0].copy()
        game.step(targets)
    got_in = game.outcome[0] == INTRUDED
    return {
        "policy": spec,
        "intruded": int(got_in.sum()),
        "their start (m)": float(np.median(start[got_in])) if got_in.any() else float("nan"),
        "urgent unchased": float(np.mean(unchased)) if unchased else float("nan"),
        "shared targets": float(np.mean(shared)) if shared else float("nan"),
        "switches": float(np.mean(switches)) if switches else float("nan"),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=1000)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--seed", type=int, default=30000)
    p.add_argument("--urgent", type=int, default=50)
    p.add_argument("--policy", action="append", default=None)
    args = p.parse_args(argv)
    rows = [study(s, args.size, args.steps, args.seed, args.urgent) for s in args.policy or ["gnn"]]
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in rows:
        cells = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in row.values()]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
