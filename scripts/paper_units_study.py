"""The paper's networks in the paper's units: ``r`` and ``p*`` in metres instead of over ``R``.

``gnn-paper`` and ``mlp-paper`` are trained at N = 10, where ``R = 1`` and the two units agree;
at larger N they differ by the factor ``R = sqrt(N / 10)``. Every variant plays the same seeded
games; the paired differences (metres minus radius) are what decide.

    python scripts/paper_units_study.py --sizes 10:20,40:10,100:5 --presets default,calibrated \\
        --seed 40000 --out docs/results/paper-units.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

VARIANTS = {
    "expert": ("expert", {}),
    "random": ("random", {}),
    "gnn-paper (over R)": ("gnn-paper", {"lengths": "radius"}),
    "gnn-paper (metres)": ("gnn-paper", {"lengths": "metres"}),
    "mlp-paper (over R)": ("mlp-paper", {"lengths": "radius"}),
    "mlp-paper (metres)": ("mlp-paper", {"lengths": "metres"}),
}


def play_variants(n: int, games: int, seed: int, preset: str) -> list[dict]:
    from dataclasses import replace

    import numba
    import torch

    from perimeter_defense.policies.registry import make_policy, policy_spec
    from perimeter_defense.policies.rollout import play
    from perimeter_defense.sim.rules import Rules
    from perimeter_defense.sim.scenarios import sample_scenario

    numba.set_num_threads(1)
    torch.set_num_threads(1)
    rules = Rules.from_options(preset=preset)
    rows = []
    for s in range(seed, seed + games):
        scenario = sample_scenario(n, seed=s, config=rules.scenario)
        for label, (policy, options) in VARIANTS.items():
            config = replace(rules.game, replan_every=policy_spec(policy).replan_every)
            start = time.perf_counter()
            result = play(
                scenario, make_policy(policy, **options), config, rules.perception, seed=s
            )
            rows.append(
                {
                    "variant": label,
                    "preset": preset,
                    "n": n,
                    "seed": s,
                    "captures": int(result.captures[0]),
                    "wall": time.perf_counter() - start,
                }
            )
        print(f"{preset} N={n} seed {s} done", flush=True)
    return rows


def table(rows: list[dict]) -> str:
    lines = [
        "| preset | N | games | variant | fraction caught | / expert"
        " | metres - over R (captures) |",
        "|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["preset"], r["n"]) for r in rows})
    for preset, n in keys:
        sub = [r for r in rows if r["preset"] == preset and r["n"] == n]
        by = {v: {r["seed"]: r["captures"] for r in sub if r["variant"] == v} for v in VARIANTS}
        seeds = sorted(by["expert"])
        expert = sum(by["expert"].values())
        for v in VARIANTS:
            x = [by[v][s] / n for s in seeds]
            m = sum(x) / len(x)
            sd = math.sqrt(sum((a - m) ** 2 for a in x) / max(len(x) - 1, 1))
            diff = ""
            if v.endswith("(metres)"):
                ref = by[v.replace("(metres)", "(over R)")]
                d = [by[v][s] - ref[s] for s in seeds]
                dm = sum(d) / len(d)
                se = math.sqrt(sum((a - dm) ** 2 for a in d) / max(len(d) - 1, 1) / len(d))
                diff = f"{dm:+.2f} ± {se:.2f}"
            lines.append(
                f"| {preset} | {n} | {len(seeds)} | {v} | {m:.3f} ± {sd:.3f} | "
                f"{sum(by[v].values()) / max(expert, 1):.3f} | {diff} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10:20,40:10,100:5")
    parser.add_argument("--presets", default="default,calibrated")
    parser.add_argument("--seed", type=int, default=40_000)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows: list[dict] = []
    for preset in args.presets.split(","):
        for item in args.sizes.split(","):
            n, games = (int(v) for v in item.split(":"))
            rows += play_variants(n, games, args.seed, preset)
            if args.out is not None:
                record = {"command": "python scripts/paper_units_study.py", "rows": rows}
                args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
