"""Whole games at large N: wall time, steps and captures of one game per policy.

The per-step figures of :mod:`~perimeter_defense.experiments.benchmark_scaling` time one
step at the costliest state; a user waits for whole games, whose cost also depends on how
often each policy re-plans (every event included) and how the state thins out. Each
policy plays the same seeded ``N``-vs-``N`` game at its registry re-planning interval, on
one core; the shipped ``gnn`` is also played with two threads (numba and PyTorch) to give
the speed-up of both cores on one game.

``perimeter-defense benchmark --large`` runs it (off by default and in ``--quick``: one
1000-vs-1000 game takes minutes per policy), and then :func:`huge_section`: whole
10,000-vs-10,000 games of ``gnn`` and ``random``, each in a fresh process so that its peak
memory is its own (tens of minutes each).
"""

from __future__ import annotations

import multiprocessing
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from perimeter_defense.experiments.measure import Figures

#: Team size and policies of the large section.
LARGE_SIZE = 1000
LARGE_POLICIES = ("gnn", "mlp", "greedy", "random", "gnn-paper", "expert")
#: Team size and policies of the huge section (the expert's dense matching does not fit).
HUGE_SIZE = 10_000
HUGE_POLICIES = ("gnn", "random")


def _threads(count: int) -> None:
    import numba
    import torch

    numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    torch.set_num_threads(count)


def game_wall(policy: str, n: int, seed: int = 0, threads: int = 1) -> dict[str, float]:
    """Seconds, steps and captures of one ``n``-vs-``n`` game of ``policy``."""
    from perimeter_defense.policies.registry import make_policy, policy_spec
    from perimeter_defense.policies.rollout import play
    from perimeter_defense.sim.game import GameConfig
    from perimeter_defense.sim.scenarios import sample_scenario

    _threads(threads)
    spec = policy_spec(policy)
    # threads=None: a learned policy keeps the thread count set here instead of its own 1
    options: dict[str, Any] = {"threads": None} if spec.learned else {}
    built = make_policy(policy, **options)
    scenario = sample_scenario(n, seed=seed)
    start = time.perf_counter()
    result = play(scenario, built, GameConfig(replan_every=spec.replan_every), seed=seed)
    seconds = time.perf_counter() - start
    _threads(1)
    return {
        "game_s": seconds,
        "steps": float(result.steps[0]),
        "captures": float(result.captures[0]),
        "ms_per_step": 1e3 * seconds / max(int(result.steps[0]), 1),
    }


def large_section(
    quick: bool, n: int = LARGE_SIZE, policies: tuple[str, ...] = LARGE_POLICIES
) -> Figures:
    """Benchmark section: one whole game per policy at team size ``n``, and ``gnn`` on two
    threads against one."""
    from perimeter_defense.experiments.evaluation import warm_up

    warm_up()
    figures: Figures = {}
    for policy in policies:
        for key, value in game_wall(policy, n).items():
            figures[f"{policy}_n{n}_{key}"] = value
    if "gnn" in policies:
        two = game_wall("gnn", n, threads=2)
        figures[f"gnn_n{n}_two_threads_game_s"] = two["game_s"]
        figures[f"gnn_n{n}_two_threads_speedup"] = figures[f"gnn_n{n}_game_s"] / two["game_s"]
    return figures


def _game_in_fresh_process(policy: str, n: int, seed: int) -> dict[str, float]:
    from perimeter_defense.experiments.evaluation import warm_up

    warm_up()
    figures = game_wall(policy, n, seed)
    # ru_maxrss is in kB on Linux: the peak of this process, which played only this game
    figures["peak_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    figures["caught"] = figures["captures"] / n
    return figures


def huge_section(
    quick: bool,
    n: int = HUGE_SIZE,
    policies: tuple[str, ...] = HUGE_POLICIES,
    baseline_n: int = LARGE_SIZE,
) -> Figures:
    """Benchmark section: one whole ``n``-vs-``n`` game per policy, each in a fresh process
    (its wall time, steps, captures, fraction caught and peak resident memory), against the
    same policy's whole game at ``baseline_n`` in the same kind of process: the ratio of the
    two is how a whole game scales with the team size."""
    figures: Figures = {}
    context = multiprocessing.get_context("spawn")  # a fresh process: its own peak memory
    for policy in policies:
        for size in (baseline_n, n):
            with ProcessPoolExecutor(1, mp_context=context) as pool:
                played = pool.submit(_game_in_fresh_process, policy, size, 0).result()
            for key, value in played.items():
                figures[f"{policy}_n{size}_{key}"] = value
        figures[f"{policy}_n{n}_vs_n{baseline_n}"] = (
            figures[f"{policy}_n{n}_game_s"] / figures[f"{policy}_n{baseline_n}_game_s"]
        )
    return figures
