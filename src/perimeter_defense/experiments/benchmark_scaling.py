"""Scaling: per-step cost of the game and of each policy from N = 10 to N = 10,000, one core.

A step is what the rollout does between two states: the policy's decision (perception
included), the intruders' opponents and the motion, timed at the initial state of a paper
scenario (every agent alive: the costliest step of a game). ``game`` is the game alone: the
defenders hold (no decision), the intruders still look for their most threatening defender.
The dense reference (:func:`~perimeter_defense.sim.perception.forced_path` ``"dense"``: every
defender against every agent, as before the sparse path existed) is timed in the same run up
to ``DENSE_MAX``. The exponent is the slope of a least-squares line through
``log(per-step time)`` against ``log N`` from ``N = 100`` up.

``python -m perimeter_defense.experiments.benchmark_scaling --out docs/scaling.png`` runs the
full sizes and writes the log-log figure and the figures as JSON beside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from perimeter_defense.experiments.measure import Figures

#: Team sizes of the full and the quick run.
SIZES = (10, 30, 100, 300, 1000, 3000, 10000)
QUICK_SIZES = (10, 100, 300)
#: Largest N at which the dense reference and the expert (a dense matching) are timed.
DENSE_MAX = 1000
EXPERT_MAX = 1000
#: The game alone (defenders hold; intruders still search their most threatening defender).
GAME = "game"
POLICIES = (GAME, "random", "greedy", "mlp", "gnn", "expert")


def _one_core() -> None:
    import numba
    import torch

    numba.set_num_threads(1)
    torch.set_num_threads(1)


def step_time(policy_name: str, n: int, steps: int, method: str | None = None) -> float:
    """Smallest wall-clock seconds of one step of ``policy_name`` at team size ``n``."""
    from perimeter_defense.policies.registry import make_policy
    from perimeter_defense.sim.game import Game
    from perimeter_defense.sim.perception import forced_path
    from perimeter_defense.sim.scenarios import sample_scenario

    scenario = sample_scenario(n, seed=0)
    with forced_path(method):
        game = Game(scenario)
        policy = None if policy_name == GAME else make_policy(policy_name)
        hold = np.full(game.defender_alive.shape, -1, dtype=np.int64)
        if policy is not None:
            policy.reset(game, np.random.default_rng(0))
        times = []
        for k in range(steps + 1):  # the first step compiles and warms the caches
            start = time.perf_counter()
            targets = hold if policy is None else policy.act(game)
            game.step(targets, game.intruder_opponents(targets))
            if k:
                times.append(time.perf_counter() - start)
    return float(np.min(times))  # the least disturbed step (the state barely changes)


def fit_exponent(sizes: list[int], seconds: list[float], start: int = 100) -> float:
    """Slope of ``log(seconds)`` against ``log(N)`` over the sizes ``>= start``."""
    pts = [(np.log(n), np.log(s)) for n, s in zip(sizes, seconds) if n >= start and s > 0]
    if len(pts) < 2:
        return float("nan")
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def measure(sizes: tuple[int, ...], steps: int, dense_max: int = DENSE_MAX) -> dict:
    """``{"default" | "dense": {policy: {N: seconds per step}}}``; ``default`` is what a
    game does (the sparse path above the size thresholds, the dense one below)."""
    from perimeter_defense.policies.registry import policy_spec

    _one_core()
    out: dict = {"default": {}, "dense": {}}
    for policy in POLICIES:
        for method in ("default", "dense"):
            row = {}
            for n in sizes:
                if method == "dense" and n > dense_max:
                    continue
                if policy != GAME and policy_spec(policy).centralised and n > EXPERT_MAX:
                    continue  # the dense matching of a centralised policy: N^2 memory
                count = 3 * steps if n <= 300 else (steps if n < 3000 else max(2, steps // 2))
                row[n] = step_time(policy, n, count, None if method == "default" else method)
            out[method][policy] = row
    return out


def figures_of(results: dict) -> Figures:
    """Flat figures: per-step ms by policy and N, exponents, dense/sparse ratios."""
    figures: Figures = {}
    for method, rows in results.items():
        for policy, row in rows.items():
            for n, seconds in row.items():
                figures[f"{method}_{policy}_n{n}_ms"] = 1000 * seconds
    for policy, row in results["default"].items():
        figures[f"exponent_{policy}"] = fit_exponent(list(row), list(row.values()))
        dense = results["dense"].get(policy, {})
        if 100 in row and 100 in dense:
            figures[f"speedup_{policy}_n100"] = dense[100] / row[100]
    speedups = [v for k, v in figures.items() if k.startswith("speedup_")]
    figures["speedup_n100_min"] = min(speedups) if speedups else float("nan")
    from perimeter_defense.policies.registry import policy_spec

    # the target is on the game and the decentralised policies (a centralised matching is N^3)
    decentralised = [p for p in POLICIES if p == GAME or not policy_spec(p).centralised]
    exponents = [figures[f"exponent_{p}"] for p in decentralised]
    figures["exponent_max"] = max(exponents)
    return figures


def scaling_section(quick: bool) -> Figures:
    """Benchmark section: per-step cost by N and policy, default path and dense reference."""
    sizes = QUICK_SIZES if quick else SIZES
    return figures_of(measure(sizes, steps=3 if quick else 5))


def draw(results: dict, path: str | Path) -> None:
    """Log-log figure of the per-step cost, default path (solid) and dense (dashed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    colours = dict(
        zip(POLICIES, ("k", "tab:grey", "tab:orange", "tab:purple", "tab:blue", "tab:red"))
    )
    for policy, row in results["default"].items():
        if not row:
            continue
        n, s = np.array(list(row)), 1000 * np.array(list(row.values()))
        slope = fit_exponent(list(row), list(row.values()))
        ax.loglog(n, s, "o-", color=colours[policy], label=f"{policy} (slope {slope:.2f})")
        dense = results["dense"].get(policy, {})
        if dense:
            ax.loglog(
                list(dense),
                1000 * np.array(list(dense.values())),
                "x--",
                color=colours[policy],
                alpha=0.6,
            )
    ref = np.array([100, 10000])
    ax.loglog(ref, 1.0 * (ref / 100), ":", color="0.6", label="slope 1")
    ax.loglog(ref, 1.0 * (ref / 100) ** 2, "-.", color="0.6", label="slope 2")
    ax.set_xlabel("team size N (N defenders vs N intruders)")
    ax.set_ylabel("wall-clock per game step (ms, one core)")
    ax.set_title("Per-step cost, one core: default path (solid) vs dense reference (dashed)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(str(path), dpi=120)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/scaling.png")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--steps", type=int, default=5)
    args = parser.parse_args(argv)
    sizes = QUICK_SIZES if args.quick else SIZES
    results = measure(sizes, steps=args.steps)
    draw(results, args.out)
    figures = figures_of(results)
    Path(args.out).with_suffix(".json").write_text(
        json.dumps({"per_step_s": results, "figures": figures}, indent=1, default=str) + "\n"
    )
    for key in sorted(figures):
        print(f"{key:32s} {figures[key]:.4g}")


if __name__ == "__main__":
    main()
