"""How well can a network predict the expert's heading label, given what information?

Trains one small network per information level on the same recorded states (a ``dagger`` run
made with ``--wide-view``: its round files hold the wide view and the heading geometry) and
scores it on held-out whole games, per team size: agreement with the heading label, and the
heading error (metres from the chosen candidate's breaching point to the expert target's,
beyond the nearest candidate's: 0 for a perfect choice).

- ``candidates``: the ten candidates alone, no messages;
- ``wide``: plus the wide view of everything the defender senses;
- ``wide+messages``: plus two rounds of defender messages and three of candidate messages;
- ``wide+defenders``: the wide view plus a histogram of every alive defender of the game
  around the perimeter (arc bins as the wide view's, three height bands), information no
  defender has: what knowing where every teammate stands would allow;
- ``oracle``: the candidates plus the expert target's breaching arc itself (fed in place of
  the wide view's sensed total): what the network makes of the answer, an upper bound.

    python scripts/information_ceiling.py --run runs/gnn-wide --rounds 0 1 --sizes 40 200 1000 \\
        --epochs 4 --json docs/results/information-ceiling.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from perimeter_defense.learn import coordination_training as training
from perimeter_defense.learn.coordination import CoordConfig, CoordinationNetwork
from perimeter_defense.learn.coordination_training import train_model, validation_scores
from perimeter_defense.learn.dagger import data_name
from perimeter_defense.learn.wide_view import ARC_BINS, WIDE_CHANNELS, arc_bins
from perimeter_defense.sim.geometry import wrap_angle

LEVELS = {
    "candidates": {"use_messages": False},
    "wide": {"use_messages": False, "wide": True},
    "wide+messages": {"wide": True, "defender_rounds": 2, "rounds": 3},
    "wide+defenders": {"use_messages": False, "wide": True},
    "oracle": {"use_messages": False, "wide": True},
}
#: Height bands of the defenders' histogram (metres over the ground).
HEIGHT_BANDS = (1.0, 3.0)
TEAM_CHANNELS = ARC_BINS * (len(HEIGHT_BANDS) + 1)


def team_view(g: dict, n: int) -> dict:
    """The wide view with every alive defender's histogram appended (see ``wide+defenders``)."""
    r = np.sqrt(n / 10)  # the default scenario's radius, R = sqrt(N / 10)
    psi = np.arctan2(g["rot"][..., 1], g["rot"][..., 0])  # (S, N)
    height = g["dxyz"][..., 2]  # r_c = 1 m: the position over r_c is in metres
    alive = g["cmask"].any(-1)
    arc = r * wrap_angle(psi[:, None, :] - psi[:, :, None])  # (S, i, j): j seen from i
    band = np.searchsorted(np.asarray(HEIGHT_BANDS), height)  # (S, j)
    slot = arc_bins(arc) * (len(HEIGHT_BANDS) + 1) + band[:, None, :]
    s_, i_, j_ = np.nonzero(alive[:, None, :] & alive[:, :, None] & ~np.eye(n, dtype=bool))
    counts = np.zeros((*psi.shape, TEAM_CHANNELS))
    np.add.at(counts, (s_, i_, slot[s_, i_, j_]), 1.0)
    out = dict(g)
    out["wide"] = np.concatenate([g["wide"], np.log1p(counts).astype(np.float32)], -1)
    return out


class TeamNetwork(CoordinationNetwork):
    """The coordination network reading the wide view and the defenders' histogram."""

    def __init__(self, config: CoordConfig) -> None:
        super().__init__(config)
        h = config.hidden
        self.wide_encoder = nn.Sequential(
            nn.Linear(WIDE_CHANNELS + TEAM_CHANNELS, h), nn.ReLU(), nn.Linear(h, h)
        )


def load_rounds(run: Path, rounds: list[int], sizes: list[int]) -> dict[int, dict]:
    groups: dict[int, dict] = {}
    for r in rounds:
        with np.load(run / data_name(r), allow_pickle=False) as z:
            for n in sizes:
                g = {k.split("_", 1)[1]: z[k] for k in z.files if k.startswith(f"n{n}_")}
                if not g:
                    raise SystemExit(f"{run / data_name(r)} holds no states of N = {n}")
                if n in groups:
                    groups[n] = {k: np.concatenate([groups[n][k], g[k]]) for k in g}
                else:
                    groups[n] = g
    return groups


def split_last_game(groups: dict[int, dict]) -> tuple[dict, dict]:
    """Hold out the last game of every size (whole games on each side)."""
    tr, va = {}, {}
    for n, g in groups.items():
        games = np.unique(g["game"])
        if len(games) < 2:
            raise SystemExit(f"N = {n} has one game; a held-out game needs two")
        hold = g["game"] == games[-1]
        tr[n] = {k: v[~hold] for k, v in g.items()}
        va[n] = {k: v[hold] for k, v in g.items()}
    return tr, va


def oracle_view(g: dict) -> dict:
    """The wide view emptied but for one channel: the expert target's arc (0 where none)."""
    out = dict(g)
    wide = np.zeros_like(g["wide"])
    wide[..., WIDE_CHANNELS - 2] = np.nan_to_num(np.clip(g["arc"], -50, 50), nan=0.0)
    out["wide"] = wide
    return out


def prepare(level: str, g: dict, n: int) -> dict:
    """The arrays a level's network reads."""
    if level == "oracle":
        return oracle_view(g)
    if level == "wide+defenders":
        return team_view(g, n)
    return g


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", type=Path, required=True)
    p.add_argument("--rounds", type=int, nargs="+", default=[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[40, 200, 1000])
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--levels", nargs="+", default=list(LEVELS), choices=list(LEVELS))
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    tr, va = split_last_game(load_rounds(args.run, args.rounds, args.sizes))
    network = training.CoordinationNetwork
    rows = []
    for level in args.levels:
        extra = LEVELS[level]
        config = CoordConfig(hidden=48, message=32, **{"rounds": 3, **extra})
        train = {n: prepare(level, g, n) for n, g in tr.items()}
        held = {n: prepare(level, g, n) for n, g in va.items()}
        training.CoordinationNetwork = TeamNetwork if level == "wide+defenders" else network
        if not config.wide:  # a network without the view reads the arrays it knows
            train = {n: {k: v for k, v in g.items() if k != "wide"} for n, g in train.items()}
            held = {n: {k: v for k, v in g.items() if k != "wide"} for n, g in held.items()}
        # the training split is the held-in games; the trainer's own split takes states
        model, _ = train_model(
            train, config, args.epochs, seed=0, log=print, temperature=0.5, split_by="games"
        )
        acc, err = validation_scores(model, held)
        for n in args.sizes:
            rows.append({"level": level, "n": n, "accuracy": acc[n], "heading_m": err[n]})
            print(f"{level:14s} N={n:5d} accuracy {acc[n]:.3f} heading error {err[n]:.2f} m")
    states = {n: int(len(g["label"])) for n, g in tr.items()}
    held_states = {n: int(len(g["label"])) for n, g in va.items()}
    print(
        "| information | " + " | ".join(f"N = {n}: accuracy, error (m)" for n in args.sizes) + " |"
    )
    print("|---|" + "---|" * len(args.sizes))
    for level in args.levels:
        cells = [
            f"{r['accuracy']:.3f}, {r['heading_m']:.2f}"
            for n in args.sizes
            for r in rows
            if r["level"] == level and r["n"] == n
        ]
        print(f"| {level} | " + " | ".join(cells) + " |")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "run": str(args.run),
                    "rounds": args.rounds,
                    "epochs": args.epochs,
                    "train_states": states,
                    "held_out_states": held_states,
                    "rows": rows,
                },
                indent=1,
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
