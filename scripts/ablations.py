"""Ablations of the learned policy, each measured like the shipped one.

Every variant is built with the package's own commands (``generate`` and ``train``, printed as
they run) and scored in closed loop with paired seeds on the default scenario and ``matched``
intruders (trial ``t`` plays ``sample_scenario(N, seed=t)``), as ``evaluate`` does. The network
is the paper's (``train``), played with this project's local rules around it (catchable,
commit; ``perimeter_defense.learn.learned.GNNPolicy``) and the hand negotiation, the recipe the
previous release shipped as ``gnn``:

- ``K``: hops of the graph filters (1, 2, 3 = shipped, 4);
- ``N_A^f``: intruders sensed per defender (1, 3, 5, 10 = shipped);
- positions only: without each candidate's payoff among the inputs;
- DAgger: one aggregation round of states visited by ``gnn-paper+negotiate`` games of the
  shipped recipe's network;
- no negotiation: the shipped network, every defender taking its own best candidate;
- mlp: the same network without graph filters (and so without negotiation);
- mlp with negotiation: the mlp network with the gnn's negotiation (2 K rounds of K hops).

Usage: ``python scripts/ablations.py --out ablations [--trials 20] [--sizes 10,40]``. Writes
``ablations.md`` and ``ablations.json`` into the output folder.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from perimeter_defense.cli import main as cli
from perimeter_defense.learn.checkpoint import load_checkpoint
from perimeter_defense.learn.learned import GNNPolicy, MLPPolicy
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.scenarios import sample_scenario

SAMPLES = 100_000
EPOCHS = 20


def run(args: list[str]) -> None:
    print("$ perimeter-defense " + " ".join(args), flush=True)
    if cli(args) != 0:
        raise SystemExit(f"command failed: {' '.join(args)}")


def dataset(work: Path, sensed: int, dagger_from: Path | None = None) -> Path:
    folder = work / (f"data-fa{sensed}" + ("-dagger" if dagger_from else ""))
    common = ["--samples", str(SAMPLES), "--team-size", "10", "--no-progress"]
    run(["generate", *common, "--n-intruder-features", str(sensed), "--out", str(folder)])
    if dagger_from is not None:
        run(
            ["generate", "--samples", str(SAMPLES // 2), "--team-size", "10", "--no-progress"]
            + ["--n-intruder-features", str(sensed), "--out", str(folder)]
            + ["--dagger-policy", "gnn-paper+negotiate", "--dagger-checkpoint", str(dagger_from)]
        )
    return folder


def network(work: Path, name: str, data: Path, *options: str) -> Path:
    out = work / f"run-{name}"
    run(
        ["train", "--data", str(data), "--out", str(out), "--epochs", str(EPOCHS), "--no-progress"]
        + list(options)
    )
    return out / "best.pt"


def closed_loop(policy: str, checkpoint: Path, sizes, trials: int, **options) -> dict[int, float]:
    """Mean fraction caught per team size over paired seeds, re-planning every step.

    ``gnn`` is the network with the local rules around it (catchable, commit) and, unless
    ``options`` say otherwise, the hand negotiation of ``2 K`` rounds of ``K`` hops.
    """
    if policy == "gnn":
        hops = int(load_checkpoint(checkpoint)[1]["model_config"]["hops"])
        options = {"negotiation_rounds": 2 * max(hops, 1), **options}
    kind = GNNPolicy if policy == "gnn" else MLPPolicy
    out = {}
    for n in sizes:
        caught = []
        for t in range(trials):
            result = play(sample_scenario(n, seed=t), kind(checkpoint, **options), seed=t)
            caught.append(int(result.captures[0]) / n)
        out[n] = float(np.mean(caught))
    return out


def main() -> None:
    global SAMPLES, EPOCHS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        required=True,
        help="folder for datasets, runs, ablations.md and ablations.json (required)",
    )
    parser.add_argument(
        "--trials",
        type=int,
        default=20,
        help="paired seeded games per variant and team size (default: 20)",
    )
    parser.add_argument(
        "--sizes",
        nargs="+",
        default=["10,40"],
        metavar="N",
        help="team sizes of the closed-loop scores, as A,B or A B (default: 10,40)",
    )
    parser.add_argument(
        "--samples",
        type=int,
        default=SAMPLES,
        help=f"expert-labelled states per dataset (default: {SAMPLES})",
    )
    parser.add_argument(
        "--epochs", type=int, default=EPOCHS, help=f"epochs per network (default: {EPOCHS})"
    )
    args = parser.parse_args()
    SAMPLES, EPOCHS = args.samples, args.epochs
    try:
        sizes = tuple(int(s) for part in args.sizes for s in part.split(",") if s)
    except ValueError:
        parser.error(f"--sizes expects team sizes such as 10,40; got {' '.join(args.sizes)!r}")
    work = Path(args.out)
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    data10 = dataset(work, 10)
    shipped = network(work, "shipped", data10)
    variants: list[tuple[str, str, Path, dict]] = [("shipped recipe", "gnn", shipped, {})]
    for k in (1, 2, 4):
        variants.append((f"K = {k}", "gnn", network(work, f"k{k}", data10, "--hops", str(k)), {}))
    for sensed in (1, 3, 5):
        data = dataset(work, sensed)
        variants.append((f"N_A^f = {sensed}", "gnn", network(work, f"fa{sensed}", data), {}))
    variants.append(
        ("positions only", "gnn", network(work, "positions", data10, "--positions-only"), {})
    )
    dagger = dataset(work, 10, dagger_from=shipped)
    variants.append(("DAgger, one round", "gnn", network(work, "dagger", dagger), {}))
    variants.append(("no negotiation", "gnn", shipped, {"negotiation_rounds": 0}))
    mlp = network(work, "mlp", data10, "--model", "mlp-paper")
    variants.append(("mlp", "mlp", mlp, {}))
    negotiation = {"negotiation_rounds": 6, "negotiation_reach": 3}
    variants.append(("mlp with negotiation", "mlp", mlp, negotiation))

    rows = []
    for label, policy, checkpoint, options in variants:
        _, meta = load_checkpoint(checkpoint)
        fractions = closed_loop(policy, checkpoint, sizes, args.trials, **options)
        accuracy = float(meta["val_accuracy"])
        rows.append({"variant": label, "val_accuracy": accuracy, "fraction_caught": fractions})
        print(label, fractions, flush=True)

    lines = [
        "| variant | validation accuracy | " + " | ".join(f"N = {n}" for n in sizes) + " |",
        "|---|---|" + "---|" * len(sizes),
    ]
    for row in rows:
        cells = " | ".join(f"{row['fraction_caught'][n]:.3f}" for n in sizes)
        lines.append(f"| {row['variant']} | {row['val_accuracy']:.3f} | {cells} |")
    minutes = (time.perf_counter() - start) / 60
    lines.append("")
    lines.append(
        f"Fraction caught, mean of {args.trials} paired games per size; {minutes:.0f} min."
    )
    (work / "ablations.md").write_text("\n".join(lines) + "\n")
    (work / "ablations.json").write_text(json.dumps(rows, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
