"""Where the expert's target ranks among what a defender senses, by several orderings.

    python scripts/candidate_rank_study.py --sizes 200 1000 --steps 0 200 --seed 30000

plays one expert game per size (the centralised matching, paper eq. 5, re-planned every
step), and at each listed step ranks every defender's expert target among the intruders that
defender senses: by distance (the paper's ``N_A^f`` nearest), by the arc from its azimuth to
the intruder's, and by the arc to the pair's breaching point (paper eq. 3). A candidate set of
the first ``k`` of an ordering holds the target as often as the "top k" columns say.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from perimeter_defense.policies.expert import ExpertPolicy
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.perception import sensed_intruders
from perimeter_defense.sim.scenarios import sample_scenario
from perimeter_defense.sim.solver import solve_pairs

ORDERINGS = ("distance", "azimuth arc", "breaching arc")


def orderings(game: Game) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The sensed mask ``(N, M)`` of game 0 and each ordering's key ``(N, M)`` (lower first)."""
    r = game.radius
    sensed, distance = sensed_intruders(
        game.defenders,
        game.intruders,
        r,
        game.defender_alive,
        game.intruder_alive,
        game.perception_config,
    )
    d, a = game.defenders[0], game.intruders[0]
    n, m = d.shape[0], a.shape[0]
    theta, _ = solve_pairs(
        np.broadcast_to(d[:, None], (n, m, 2)),
        np.broadcast_to(a[None], (n, m, 2)),
        r,
        game.config.speed_ratio,
        validate=False,
    )
    psi_a = np.arctan2(a[:, 1], a[:, 0])
    keys = {
        "distance": distance[0],
        "azimuth arc": r * np.abs(wrap_angle(psi_a[None] - d[:, :1])),
        "breaching arc": r * np.abs(wrap_angle(theta - d[:, :1])),
    }
    return sensed[0], keys


def ranks(game: Game, targets: np.ndarray) -> dict[str, np.ndarray]:
    """Rank (0: first) of each targeted defender's target under each ordering."""
    sensed, keys = orderings(game)
    who = np.flatnonzero((targets >= 0) & game.defender_alive[0])
    out = {}
    for name, key in keys.items():
        key = np.where(sensed, key, np.inf)
        mine = key[who, targets[who]]
        out[name] = (key[who] < mine[:, None]).sum(axis=1)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[40, 200, 1000])
    p.add_argument("--steps", type=int, nargs="+", default=[0, 200])
    p.add_argument("--seed", type=int, default=30000)
    p.add_argument("--top", type=int, nargs="+", default=[1, 10, 30])
    args = p.parse_args(argv)
    heads = " | ".join(f"top {k}" for k in args.top)
    print(f"| N | step | ordering | median rank | {heads} |")
    print("|---|---|---|---|" + "---|" * len(args.top))
    for n in args.sizes:
        game = Game(sample_scenario(n, seed=args.seed))
        expert = ExpertPolicy()
        step = 0
        for at in sorted(args.steps):
            while step < at and not game.done.all():
                game.step(expert.act(game))
                step += 1
            found = ranks(game, expert.act(game)[0])
            for name in ORDERINGS:
                rank = found[name]
                med = float(np.median(rank)) if rank.size else math.nan
                tops = " | ".join(f"{np.mean(rank < k):.3f}" for k in args.top)
                print(f"| {n} | {step} | {name} | {med:.0f} | {tops} |")
    return 0


if __name__ == "__main__":
    main()
