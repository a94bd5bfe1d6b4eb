"""Duplicate pursuit by policy and team size: the share of pursued intruders that two or more
defenders chase at the same decision, over whole paired games, with the share of decisions that
leave a live target for another (switches) and the fraction caught.

Each policy is ``LABEL=POLICY`` or ``LABEL=POLICY:CHECKPOINT``; sizes are ``N:GAMES``.

    python scripts/duplicate_pursuit_study.py --sizes 10:5,40:3,200:2,1000:1 --seed 30000 \\
        --policies expert=expert gnn=gnn random=random greedy=greedy mlp=mlp \\
        --json docs/results/duplicate-pursuit.json --figure docs/duplicate-pursuit.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def parse_policy(text: str) -> tuple[str, str, str | None]:
    label, _, spec = text.partition("=")
    policy, _, checkpoint = spec.partition(":")
    if not label or not policy:
        raise SystemExit(f"duplicate_pursuit_study: expected LABEL=POLICY[:FILE]; got {text!r}")
    return label, policy, checkpoint or None


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    for label in dict.fromkeys(r["label"] for r in rows):
        mine = sorted((r for r in rows if r["label"] == label), key=lambda r: r["team_size"])
        sizes = [r["team_size"] for r in mine]
        left.plot(sizes, [r["duplicate_fraction"] for r in mine], "o-", label=label)
        caught = [sum(r["fraction_caught_per_game"]) / r["games"] for r in mine]
        right.plot(sizes, caught, "o-", label=label)
    for ax, title in ((left, "pursued intruders chased by 2 or more"), (right, "fraction caught")):
        ax.set_xscale("log")
        ax.set_xlabel("team size N")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    right.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    from perimeter_defense.experiments.pursuit import candidate_sharing, duplicate_pursuit
    from perimeter_defense.reading import read_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", nargs="+", type=parse_policy, required=True)
    parser.add_argument("--sizes", default="10:5,40:3,200:2,1000:1")
    parser.add_argument("--seed", type=int, default=30_000)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument(
        "--keep", action="store_true", help="keep the rows already in --json, add the others"
    )
    args = parser.parse_args()
    rows, sharing = [], []
    if args.keep and args.json is not None and args.json.exists():
        rows = read_json(args.json, "kept rows")["rows"]  # a key given twice is refused
    done = {(r["label"], r["team_size"]) for r in rows}
    for item in args.sizes.split(","):
        n, games = (int(v) for v in item.split(":"))
        shared = {"team_size": n, **candidate_sharing(n, seed=args.seed)}
        sharing.append(shared)
        print(
            f"N={n}: {shared['defenders_per_candidate']:.1f} defenders per candidate intruder,"
            f" {shared['pairs_within_hops']:.2f} of their pairs within K hops"
        )
        for label, policy, checkpoint in args.policies:
            if (label, n) in done:
                continue
            row = duplicate_pursuit(policy, n, games, args.seed, checkpoint=checkpoint)
            rows.append({"label": label, **row})
            caught = sum(row["fraction_caught_per_game"]) / games
            print(
                f"N={n} {label}: duplicate {row['duplicate_fraction']:.3f},"
                f" switches {row['switch_fraction']:.3f}, caught {caught:.3f}"
            )
            if args.json is not None:
                record = {
                    "command": " ".join(["python", *sys.argv]),
                    "rows": rows,
                    "candidate_sharing": sharing,
                }
                args.json.write_text(json.dumps(record, indent=1) + "\n")
    if args.figure is not None:
        figure(rows, args.figure)


if __name__ == "__main__":
    main()
