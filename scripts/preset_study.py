"""Sensitivity of the expert's and random's fraction caught to the settings the paper leaves out.

Each setting the paper does not state (intruder spawn region, defenders' starting elevations,
capture radius, intruder strategy, re-planning rate) is varied alone from the default, and a few
combinations are tried; every setting plays the same seeded games at N = 2, 4, 6, 8, 10. The
result (JSON) and a figure show how far each setting moves the two columns of the paper's
Table 1 that need no learning, and which setting comes closest (mean absolute error).

    python scripts/preset_study.py --games 40 --out docs/results/preset-study.json \\
        --figure docs/preset_study.png
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.io import atomic_write_text
from perimeter_defense.policies.registry import make_policy
from perimeter_defense.policies.rollout import play
from perimeter_defense.reading import unique_keys
from perimeter_defense.sim.rules import Rules
from perimeter_defense.sim.scenarios import sample_scenario

SIZES = (2, 4, 6, 8, 10)
#: The paper's Table 1 (fraction caught; expert and random rows).
PAPER = {"expert": (0.50, 0.57, 0.60, 0.69, 0.66), "random": (0.30, 0.32, 0.28, 0.26, 0.33)}
DEG = math.pi / 180

#: Settings tried: name -> rule options (flat names of ``Rules.from_options``).
SETTINGS: dict[str, dict[str, Any]] = {
    "default": {},
    "square half-width 3R": {"arena_half_width": 3.0},
    "square half-width 2R": {"arena_half_width": 2.0},
    "annulus R-3R": {"scenario": "annulus"},
    "annulus R-2R": {"scenario": "annulus", "annulus_outer": 2.0},
    "annulus 2R-4R": {"scenario": "annulus", "annulus_inner": 2.0, "annulus_outer": 4.0},
    "defenders high (60-90 deg)": {"elevation_min": 60 * DEG},
    "defenders low (0-30 deg)": {"elevation_max": 30 * DEG},
    "capture radius 0.01": {"capture_radius": 0.01, "dt": 0.005},
    "capture radius 0.1": {"capture_radius": 0.1},
    "intruders threat": {"intruder_strategy": "threat"},
    "intruders radial": {"intruder_strategy": "radial"},
    "re-plan every 50 steps": {"replan_every": 50},
}


def fraction_caught(policy: str, n: int, rules: Rules, games: int, seed: int) -> list[float]:
    """Fraction caught in each of ``games`` seeded games (batched)."""
    scenario = sample_scenario(n, seed=seed, games=games, config=rules.scenario)
    result = play(scenario, make_policy(policy), rules.game, rules.perception, seed=seed)
    return (result.captures / n).tolist()


def study(settings: dict[str, dict[str, Any]], games: int, seed: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, options in settings.items():
        rules = Rules.from_options(**options)
        start = time.perf_counter()
        entry: dict[str, Any] = {"options": options}
        for policy in ("expert", "random"):
            per_size = [fraction_caught(policy, n, rules, games, seed) for n in SIZES]
            entry[policy] = [float(np.mean(f)) for f in per_size]
            entry[f"{policy}_std"] = [float(np.std(f)) for f in per_size]
            entry[f"{policy}_mae"] = float(
                np.mean(np.abs(np.array(entry[policy]) - np.array(PAPER[policy])))
            )
        entry["seconds"] = time.perf_counter() - start
        out[name] = entry
        print(
            f"{name:32s} expert {' '.join(f'{v:.2f}' for v in entry['expert'])} "
            f"(MAE {entry['expert_mae']:.3f})  random "
            f"{' '.join(f'{v:.2f}' for v in entry['random'])}"
            f" (MAE {entry['random_mae']:.3f})  {entry['seconds']:.0f} s",
            flush=True,
        )
    return out


def plot(results: dict[str, Any], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, sharey=True)
    from matplotlib import colormaps

    colors = colormaps["tab20"]
    for ax, policy in zip(axes, ("expert", "random")):
        for k, (name, entry) in enumerate(results.items()):
            style = "-" if k < 10 else ":"
            ax.plot(
                SIZES, entry[policy], style, marker=".", lw=1.2, color=colors(k % 20), label=name
            )
        ax.plot(SIZES, PAPER[policy], "k--", lw=2.5, label="paper (Table 1)")
        ax.set_title(policy)
        ax.set_xlabel("team size N")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of intruders caught")
    axes[1].legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=40, help="paired games per size (default 40)")
    parser.add_argument("--seed", type=int, default=20000, help="seed of game 0 (default 20000)")
    parser.add_argument("--only", nargs="*", help="names of the settings to run (default: all)")
    parser.add_argument("--extra", help="JSON object of more settings: name -> rule options")
    parser.add_argument("--out", type=Path, help="write the results as JSON here")
    parser.add_argument("--figure", type=Path, help="write the figure (PNG) here")
    args = parser.parse_args()
    settings = dict(SETTINGS)
    if args.extra:
        settings.update(json.loads(args.extra, object_pairs_hook=unique_keys))
    if args.only:
        settings = {k: settings[k] for k in args.only}
    results = study(settings, args.games, args.seed)
    if args.out:
        atomic_write_text(args.out, json.dumps(results, indent=1) + "\n")
    if args.figure:
        plot(results, args.figure)


if __name__ == "__main__":
    main()
