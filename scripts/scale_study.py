"""Learned coordination at every scale: paired games of networks against the expert and random.

Each variant is ``LABEL=POLICY`` or ``LABEL=POLICY:CHECKPOINT``; every variant plays the same
seeded games at every size (``N:GAMES``), one ``perimeter-defense evaluate`` run per variant
and size under ``--out`` (rerunning resumes them). ``expert`` and ``random`` must be among the
variants: the table gives each variant's fraction caught (mean ± sd over games), its captures
over the expert's, the share of the random-to-expert gap it closes and, with ``--reference``,
its paired difference in captures against that variant (mean ± standard error).

    python scripts/scale_study.py --sizes 40:10,200:5,1000:2 --seed 30000 --out runs/scale \\
        --variants expert=expert random=random gnn=gnn gnn-old=gnn:runs/gnn-v0.2.pt \\
        --reference gnn-old --json docs/results/scale-study.json
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

CLI = str(Path(sys.executable).with_name("perimeter-defense"))


def parse_variant(text: str) -> tuple[str, str, str | None]:
    label, _, spec = text.partition("=")
    policy, _, checkpoint = spec.partition(":")
    if not label or not policy:
        raise SystemExit(f"scale_study: expected LABEL=POLICY[:CHECKPOINT]; got {text!r}")
    return label, policy, checkpoint or None


def parse_sizes(text: str) -> list[tuple[int, int]]:
    return [tuple(int(v) for v in item.split(":")) for item in text.split(",")]  # type: ignore[misc]


def run_variant(
    out: Path, label: str, policy: str, checkpoint: str | None, n: int, games: int, seed: int
) -> Path:
    folder = out / f"{label}-n{n}"
    command = [CLI, "evaluate", "--policies", policy, "--sizes", str(n), "--trials", str(games)]
    command += ["--seed", str(seed), "--workers", "1", "--no-progress", "--out", str(folder)]
    if checkpoint:
        command += ["--checkpoint", f"{policy}={checkpoint}"]
    print(" ".join(command), flush=True)
    subprocess.run(command, check=True)
    return folder


def captures(folder: Path, policy: str) -> dict[int, int]:
    """Captures of each game (keyed by seed) of ``policy`` in an evaluate folder."""
    with open(folder / "results.csv") as f:
        return {
            int(r["seed"]): int(r["captures"]) for r in csv.DictReader(f) if r["policy"] == policy
        }


def summarise(games: dict[str, dict[int, int]], n: int, reference: str | None) -> list[dict]:
    seeds = sorted(set.intersection(*(set(g) for g in games.values())))
    total = {k: sum(g[s] for s in seeds) for k, g in games.items()}
    mean = {k: total[k] / (n * len(seeds)) for k in games}
    rows = []
    for label, g in games.items():
        x = [g[s] / n for s in seeds]
        sd = math.sqrt(sum((v - mean[label]) ** 2 for v in x) / max(len(x) - 1, 1))
        gap = mean["expert"] - mean["random"]
        row = {
            "variant": label,
            "team_size": n,
            "games": len(seeds),
            "fraction_caught": mean[label],
            "sd": sd,
            "over_expert": total[label] / max(total["expert"], 1),
            "gap_closed": (mean[label] - mean["random"]) / gap if gap > 0 else float("nan"),
        }
        if reference is not None and label != reference:
            d = [g[s] - games[reference][s] for s in seeds]
            m = sum(d) / len(d)
            se = math.sqrt(sum((v - m) ** 2 for v in d) / max(len(d) - 1, 1) / len(d))
            row["vs_reference"] = {"mean": m, "se": se}
        rows.append(row)
    return rows


def markdown(rows: list[dict], reference: str | None) -> str:
    head = "| variant | N | games | fraction caught | / expert | gap closed |"
    rule = "|---|---|---|---|---|---|"
    if reference:
        head += f" captures - {reference} |"
        rule += "---|"
    lines = [head, rule]
    for r in rows:
        line = (
            f"| {r['variant']} | {r['team_size']} | {r['games']} | "
            f"{r['fraction_caught']:.3f} ± {r['sd']:.3f} | {r['over_expert']:.3f} | "
            f"{r['gap_closed']:.2f} |"
        )
        if reference:
            v = r.get("vs_reference")
            line += f" {v['mean']:+.1f} ± {v['se']:.1f} |" if v else " |"
        lines.append(line)
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", required=True, type=parse_variant)
    parser.add_argument("--sizes", type=parse_sizes, default=parse_sizes("40:10,200:5,1000:2"))
    parser.add_argument("--seed", type=int, default=30_000)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--reference", default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    labels = [v[0] for v in args.variants]
    if "expert" not in labels or "random" not in labels:
        raise SystemExit("scale_study: the variants must include expert and random")
    rows = []
    for n, games in args.sizes:
        found = {}
        for label, policy, checkpoint in args.variants:
            folder = run_variant(args.out, label, policy, checkpoint, n, games, args.seed)
            found[label] = captures(folder, policy)
        rows += summarise(found, n, args.reference)
    print(markdown(rows, args.reference))
    if args.json is not None:
        record = {"command": " ".join(sys.argv), "seed": args.seed, "rows": rows}
        args.json.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
