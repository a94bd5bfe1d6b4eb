"""Benchmark sections of the simulator: the one-on-one solver, the expert, the game loop."""

from __future__ import annotations

import time
from functools import partial

import numpy as np

from perimeter_defense.experiments.measure import Figures, best_time, timed
from perimeter_defense.policies.baselines import GreedyPolicy
from perimeter_defense.policies.expert import (
    ExpertPolicy,
    brute_force_assignment,
    expert_assignment,
    matching_score,
)
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import GameConfig
from perimeter_defense.sim.payoffs import negative_payoffs, payoff_matrix
from perimeter_defense.sim.scenarios import sample_scenario
from perimeter_defense.sim.solver import solve_pair_scipy, solve_pairs


def _random_pairs(count: int, rng: np.random.Generator, radius: float = 1.0):
    """``count`` random defender-intruder pairs: defenders uniform on the dome, intruders at
    distances uniform in ``(R, 5 sqrt(2) R)``, the paper's arena corner to corner."""
    defenders = np.stack(
        [rng.uniform(-np.pi, np.pi, count), np.arcsin(rng.uniform(0.0, 1.0, count))], axis=-1
    )
    r = radius * rng.uniform(1.0 + 1e-9, 5.0 * np.sqrt(2.0), count)
    a = rng.uniform(-np.pi, np.pi, count)
    return defenders, np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def solver_section(quick: bool) -> Figures:
    """One-on-one solver throughput (single-threaded numba kernel) against per-pair scipy."""

    rng = np.random.default_rng(0)
    count = 200_000 if quick else 1_000_000
    baseline_count = 50 if quick else 300
    defenders, intruders = _random_pairs(count, rng)
    solve_pairs(defenders[:8], intruders[:8], 1.0, validate=False)  # compile or load the kernel
    fast = best_time(
        lambda: solve_pairs(defenders, intruders, 1.0, validate=False, parallel=False),
        1 if quick else 3,
    )
    fast_validated = best_time(lambda: solve_pairs(defenders, intruders, 1.0, parallel=False), 1)
    _, payoff = solve_pairs(defenders[:baseline_count], intruders[:baseline_count], 1.0)
    reference = np.empty(baseline_count)

    def baseline() -> None:
        for k in range(baseline_count):
            reference[k] = solve_pair_scipy(defenders[k], intruders[k], 1.0)[1]

    slow = best_time(baseline, 1)
    pairs_per_s = count / fast
    baseline_pairs_per_s = baseline_count / slow
    return {
        "pairs": count,
        "seconds": fast,
        "pairs_per_s": pairs_per_s,
        "pairs_per_s_validated": count / fast_validated,
        "baseline_pairs": baseline_count,
        "baseline_pairs_per_s": baseline_pairs_per_s,
        "speedup_vs_scipy": pairs_per_s / baseline_pairs_per_s,
        # accuracy beside speed: scipy's bounded search can find a local maximum only, so
        # the fast solver should never fall short of it (shortfall ~ 0), and may exceed it
        "max_payoff_shortfall_vs_scipy": float(np.max(reference - payoff)),
        "max_payoff_excess_vs_scipy": float(np.max(payoff - reference)),
    }


def expert_section(quick: bool) -> Figures:
    """Expert time (payoffs plus matching) at n = 10, 100, 1000; brute force at n <= 8.

    The payoffs are those the expert policy computes (pairs that can be negative, on every
    core); the full matrix is timed beside them for reference.
    """

    figures: Figures = {}
    warm = sample_scenario(2, seed=0)
    expert_assignment(payoff_matrix(warm.defenders[0], warm.intruders[0], warm.radius))
    negative_payoffs(warm.defenders, warm.intruders, np.ones((1, 2, 2), bool), warm.radius)
    for n in (10, 100, 1000):
        s = sample_scenario(n, seed=n)
        repeat = 1 if (quick or n == 1000) else 5
        allowed = np.ones((1, n, n), dtype=bool)
        # what the expert policy computes: only pairs whose radial bound can be negative
        payoff_s, p = timed(
            partial(negative_payoffs, s.defenders, s.intruders, allowed, s.radius), repeat
        )
        match_s, _ = timed(partial(expert_assignment, p[0]), repeat)
        full_s, _ = timed(partial(payoff_matrix, s.defenders[0], s.intruders[0], s.radius), repeat)
        figures[f"n{n}_payoff_s"] = payoff_s
        figures[f"n{n}_full_payoff_matrix_s"] = full_s
        figures[f"n{n}_pairs_solved_share"] = float(np.isfinite(p).mean())
        figures[f"n{n}_matching_s"] = match_s
        figures[f"n{n}_total_s"] = payoff_s + match_s
    for n in (4, 5, 6) if quick else (6, 7, 8):
        s = sample_scenario(n, seed=n)
        p = payoff_matrix(s.defenders[0], s.intruders[0], s.radius)
        fast, targets = timed(partial(expert_assignment, p), 20)
        slow, reference = timed(partial(brute_force_assignment, p), 1 if n >= 8 else 3)
        same = matching_score(p, targets)
        ref = matching_score(p, reference)
        figures[f"n{n}_brute_force_s"] = slow
        figures[f"n{n}_speedup_vs_brute_force"] = slow / fast
        figures[f"n{n}_agrees_with_brute_force"] = float(
            same[0] == ref[0] and abs(same[1] - ref[1]) <= 1e-9 * max(1.0, abs(ref[1]))
        )
    return figures


def game_section(quick: bool) -> Figures:
    """Game steps per second: a batch of 10-vs-10 games, and one 100-vs-100 game."""

    figures: Figures = {}
    batch = 8 if quick else 32
    # the batch plays complete games; the big game a fixed stretch of simulated time
    small_config = GameConfig(t_max=2.0) if quick else GameConfig()
    big_config = GameConfig(t_max=0.5 if quick else 3.0)
    small = sample_scenario(10, seed=0, games=batch)
    big = sample_scenario(100, seed=0)
    # the classes, not make_policy: the registry would import the learned policies (torch)
    for name, policy in (("expert", ExpertPolicy), ("greedy", GreedyPolicy)):
        play(sample_scenario(10, seed=0, games=2), policy(), GameConfig(t_max=0.05))
        start = time.perf_counter()
        result = play(small, policy(), small_config)
        seconds = time.perf_counter() - start
        figures[f"{name}_10v10_batch"] = batch
        figures[f"{name}_10v10_seconds"] = seconds
        figures[f"{name}_10v10_batch_steps_per_s"] = int(result.steps.max()) / seconds
        figures[f"{name}_10v10_game_steps_per_s"] = int(result.steps.sum()) / seconds
        start = time.perf_counter()
        result = play(big, policy(), big_config)
        seconds = time.perf_counter() - start
        figures[f"{name}_100v100_steps"] = int(result.steps.max())
        figures[f"{name}_100v100_steps_per_s"] = int(result.steps.max()) / seconds
    return figures
