"""How the settings the paper leaves out change the way its baselines scale with the team size.

The paper's `random` and `greedy` stay nearly flat from N = 10 to 100 (paper Tables 1-2); under
``--preset calibrated`` ours do not (random rises, greedy falls). Each setting here is one
reading of an unstated choice, on top of the calibrated preset: a finite sensing range (the
paper's "any number of intruders within the sensing range"), the intruders' spawn ring in
metres instead of in units of R, the defenders' start, the communication range, and the hops
of the K-hop pool that `random` and `greedy` choose from. Every setting plays the same seeded
games at every size (paired), with each policy re-planning at its registry interval as
``evaluate`` does; the output is each row's fraction caught per size and its mean absolute
error to the paper's row.

    python scripts/scaling_search.py --games 10 --out docs/results/scaling-search.json
    python scripts/scaling_search.py --only "sensing 3 m" --policies random greedy expert
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.experiments.tables import PAPER_FRACTION
from perimeter_defense.io import atomic_write_text
from perimeter_defense.policies.registry import make_policy, policy_spec
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario

SIZES = (2, 4, 6, 8, 10, 20, 40, 60, 80, 100)
DEG = math.pi / 180

#: A setting: team size -> rule options on top of the calibrated preset.
Setting = Callable[[int], dict[str, Any]]


def radius(n: int) -> float:
    """The dome radius at team size ``n`` (``R = sqrt(N / 10)``, metres)."""
    return math.sqrt(n / 10)


def ring_in_metres(width: float) -> Setting:
    """Intruders on the ring from the perimeter out to ``width`` metres beyond it at every
    N (the calibrated preset's ring is ``2 R`` wide: 2 m at N = 10, 6.3 m at N = 100)."""
    return lambda n: {"annulus_outer": 1.0 + width / radius(n)}


def ring_growing(power: float) -> Setting:
    """Intruders on a ring ``2 R`` wide up to N = 10 (the calibrated preset, where it
    matches the paper's Table 1) and ``2 R^power`` metres wide beyond (1: the preset's ring
    in units of R; 0: a ring of fixed width in metres)."""

    def options(n: int) -> dict[str, Any]:
        r = radius(n)
        width = 2.0 * r if r <= 1.0 else 2.0 * r**power
        return {"annulus_outer": 1.0 + width / r}

    return options


SETTINGS: dict[str, Setting] = {
    "calibrated": lambda n: {},
    "sensing 5 m": lambda n: {"sensing_range": 5.0},
    "sensing 3 m": lambda n: {"sensing_range": 3.0},
    "sensing 2 m": lambda n: {"sensing_range": 2.0},
    "sensing 1.5 m": lambda n: {"sensing_range": 1.5},
    "sensing 2 R": lambda n: {"sensing_range": 2.0 * radius(n)},
    "ring 2 m wide": ring_in_metres(2.0),
    "ring 2 R^0 wide past N = 10": ring_growing(0.0),
    "ring 2 R^0.5 wide past N = 10": ring_growing(0.5),
    "ring 2 R^0.5, sensing 1.5 m": lambda n: {**ring_growing(0.5)(n), "sensing_range": 1.5},
    "ring 2 R^0.75 wide past N = 10": ring_growing(0.75),
    "ring 2 R^0.25 wide past N = 10": ring_growing(0.25),
    "ring 2 R^0.5, hops 1": lambda n: {**ring_growing(0.5)(n), "hops": 1},
    "ring 2 R^0.5, hops 2": lambda n: {**ring_growing(0.5)(n), "hops": 2},
    "ring 2 R^0.25, hops 2": lambda n: {**ring_growing(0.25)(n), "hops": 2},
    "ring 2 m wide, sensing 3 m": lambda n: {**ring_in_metres(2.0)(n), "sensing_range": 3.0},
    "defenders high (60-90 deg)": lambda n: {"elevation_min": 60 * DEG},
    "defenders low (0-30 deg)": lambda n: {"elevation_max": 30 * DEG},
    "defenders 45-90 deg": lambda n: {"elevation_min": 45 * DEG},
    "defenders high, ring R-3.5R": lambda n: {"elevation_min": 60 * DEG, "annulus_outer": 3.5},
    "defenders high, ring R-4R": lambda n: {"elevation_min": 60 * DEG, "annulus_outer": 4.0},
    "defenders 45-90 deg, ring R-3.5R": lambda n: {
        "elevation_min": 45 * DEG,
        "annulus_outer": 3.5,
    },
    "communication 2 m": lambda n: {"communication_range": 2.0},
    "hops 0": lambda n: {"hops": 0},
    "hops 1": lambda n: {"hops": 1},
    "intruders threat": lambda n: {"intruder_strategy": "threat"},
}


def fraction_caught(policy: str, n: int, rules: Rules, games: int, seed: int) -> list[float]:
    """Fraction caught in each of ``games`` seeded games, the policy at its registry rate."""
    scenario = sample_scenario(n, seed=seed, games=games, config=rules.scenario)
    game = replace(rules.game, replan_every=policy_spec(policy).replan_every)
    result = play(scenario, make_policy(policy), game, rules.perception, seed=seed)
    return (result.captures / n).tolist()


def paper_row(policy: str) -> dict[int, float | None]:
    """The paper's row a policy is compared with: a baseline given another view
    (``random-wide``, ``greedy-azimuth``) against the baseline's own row."""
    return PAPER_FRACTION.get(policy.split("-")[0], {})


def mean_abs_error(values: dict[int, float], paper: dict[int, float | None]) -> float | None:
    pairs = [(v, paper[n]) for n, v in values.items() if paper.get(n) is not None]
    return float(np.mean([abs(v - p) for v, p in pairs])) if pairs else None


def study(
    settings: dict[str, Setting],
    policies: list[str],
    sizes: list[int],
    games: int,
    seed: int,
    save: Path | None = None,
) -> dict[str, Any]:
    """Every setting's rows; with ``save``, the rows so far are written there (atomically)
    after each setting, so a stopped search keeps what it finished."""
    out: dict[str, Any] = {}
    for name, setting in settings.items():
        start = time.perf_counter()
        entry: dict[str, Any] = {"options": {n: setting(n) for n in sizes}}
        for policy in policies:
            # the paper ran its expert at N <= 10 only
            at = [n for n in sizes if policy != "expert" or n <= 10]
            per = {
                n: fraction_caught(
                    policy, n, Rules.from_options(preset="calibrated", **setting(n)), games, seed
                )
                for n in at
            }
            means = {n: float(np.mean(f)) for n, f in per.items()}
            entry[policy] = means
            entry[f"{policy}_sem"] = {
                n: float(np.std(f, ddof=1) / math.sqrt(len(f))) if len(f) > 1 else 0.0
                for n, f in per.items()
            }
            entry[f"{policy}_mae"] = mean_abs_error(means, paper_row(policy))
        entry["seconds"] = time.perf_counter() - start
        out[name] = entry
        if save is not None:
            atomic_write_text(save, json.dumps(out, indent=1) + "\n")
        print(f"{name} ({entry['seconds']:.0f} s)", flush=True)
        for policy in policies:
            mae = entry[f"{policy}_mae"]
            row = " ".join(f"{n}:{v:.2f}" for n, v in entry[policy].items())
            tail = f"  MAE {mae:.3f}" if mae is not None else ""
            print(f"  {policy:12s} {row}{tail}", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=10, help="paired games per size (default 10)")
    parser.add_argument("--seed", type=int, default=20000, help="seed of game 0 (default 20000)")
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES))
    parser.add_argument("--policies", nargs="*", default=["random", "greedy"])
    parser.add_argument("--only", nargs="*", help="names of the settings to run (default: all)")
    parser.add_argument("--out", type=Path, help="write the results as JSON here")
    args = parser.parse_args()
    settings = dict(SETTINGS)
    if args.only:
        unknown = [k for k in args.only if k not in settings]
        if unknown:
            parser.error(f"unknown setting {unknown[0]!r}; choose from {', '.join(settings)}")
        settings = {k: settings[k] for k in args.only}
    study(settings, args.policies, args.sizes, args.games, args.seed, save=args.out)


if __name__ == "__main__":
    main()
