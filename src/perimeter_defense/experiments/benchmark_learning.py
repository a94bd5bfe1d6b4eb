"""Benchmark sections of learning and experiments: learned decisions, demonstrations,
evaluation cells.
"""

from __future__ import annotations

import os
import time

import numpy as np

from perimeter_defense.experiments.measure import Figures

# sizes of the later sections in each mode; keyword arguments of the section functions
# override them (the tests run each section at its smallest size)
LEARNED_SIZES = {"full": (10, 100, 1000), "quick": (10, 100)}

DATAGEN_TEAM_SIZE = 10  # the paper's demonstrations are 10-vs-10 states

#: States per worker: one default-sized shard, which keeps the solver's kernel on one core.
DATAGEN_SAMPLES = 2000

DATAGEN_REPEATS = {"full": 3, "quick": 1}

DATAGEN_BASELINE_STATES = {"full": 40, "quick": 6}

EVALUATION_SIZE = {"full": 100, "quick": 20}

#: Demonstrations in the paper's dataset (seed section 5.1), for the projected generation time.
PAPER_DEMONSTRATIONS = 10_000_000


def _mode(quick: bool) -> str:
    return "quick" if quick else "full"


def _expert_decision_ms(sizes: tuple[int, ...], repeats: int, seed: int = 0) -> dict[int, float]:
    """Median time (ms) of one expert decision of a whole team (payoffs plus matching), on
    the states :func:`perimeter_defense.learn.learned.decision_latency` times."""
    from perimeter_defense.policies.expert import ExpertPolicy
    from perimeter_defense.sim.game import Game
    from perimeter_defense.sim.scenarios import sample_scenario

    policy = ExpertPolicy()
    out: dict[int, float] = {}
    for n in sizes:
        scenario = sample_scenario(n, seed=seed)
        times = []
        for _ in range(repeats + 1):  # the first call is a warm-up
            game = Game(scenario)  # a fresh game: nothing cached from the previous call
            policy.reset(game, np.random.default_rng(seed))
            start = time.perf_counter()
            policy.act(game)
            times.append(time.perf_counter() - start)
        out[n] = 1000 * float(np.median(times[1:]))
    return out


def learned_section(quick: bool, sizes: tuple[int, ...] | None = None) -> Figures:
    """Decision latency of the shipped gnn and mlp for one step of a whole team, against the
    expert's decision (payoffs plus matching) at the same N on the same state.

    ``act_ms``: perception, candidate payoffs and the network; ``network_ms``: the forward
    pass alone. ``speedup_vs_expert`` > 1: the learned policy decides faster than the expert.
    """
    from perimeter_defense.learn.learned import decision_latency

    sizes = LEARNED_SIZES[_mode(quick)] if sizes is None else sizes
    figures: Figures = {}
    # big teams take long per call; their medians are stable with fewer repeats
    groups = [
        (tuple(n for n in sizes if n < 1000), 3 if quick else 10),
        (tuple(n for n in sizes if n >= 1000), 3),
    ]
    for group, repeats in groups:
        if not group:
            continue
        expert = _expert_decision_ms(group, repeats)
        learned = {kind: decision_latency(kind, group, repeats) for kind in ("gnn", "mlp")}
        for n in group:
            for kind, times in learned.items():
                figures[f"{kind}_n{n}_act_ms"] = times[n]["act_ms"]
                figures[f"{kind}_n{n}_network_ms"] = times[n]["network_ms"]
            figures[f"expert_n{n}_decision_ms"] = expert[n]
            for kind, times in learned.items():
                figures[f"{kind}_n{n}_speedup_vs_expert"] = expert[n] / times[n]["act_ms"]
    return figures


def _label_state_by_state(defenders, intruders, radius: float, config, pair_payoffs):
    """The obvious labelling: one state at a time, its payoff matrix from ``pair_payoffs``
    ``(defenders (N, 2), intruders (M, 2)) -> (N, M)``, then perception, the expert's matching
    (one linear assignment) and the candidate slot of its choice, as
    :func:`perimeter_defense.learn.datagen.label_states` does for a whole batch.

    Returns ``(label, status)``, both ``(S, N)``.
    """
    from perimeter_defense.learn.features import candidate_payoffs, expert_slots, intruder_block
    from perimeter_defense.policies.expert import expert_assignment
    from perimeter_defense.sim.perception import observe, perceived

    labels, statuses = [], []
    for k in range(defenders.shape[0]):
        d, a = defenders[k : k + 1], intruders[k : k + 1]
        alive_d = np.ones(d.shape[:2], dtype=bool)
        alive_a = np.ones(a.shape[:2], dtype=bool)
        obs = observe(d, a, radius, alive_d, alive_a, config.rules.perception)
        p = pair_payoffs(d[0], a[0])
        mask = perceived(obs)[0] if config.expert_sees == "candidates" else None
        targets = expert_assignment(p, mask)
        label, status = expert_slots(obs, targets[None], alive_d)
        intruder_block(obs, candidate_payoffs(obs, p[None], radius))  # the stored inputs
        labels.append(label[0])
        statuses.append(status[0])
    return np.stack(labels), np.stack(statuses)


def datagen_section(
    quick: bool, samples: int | None = None, baseline_states: int | None = None
) -> Figures:
    """Demonstrations per second of dataset generation (initial states, files written), one
    worker and every core, against labelling the same states one at a time.

    A demonstration is one labelled defender decision: a defender of a recorded state whose
    expert target is among its candidate slots (the ``labelled`` count of
    :func:`perimeter_defense.learn.datagen.throughput`). Two baselines, each one state at a time:
    the payoff matrix from per-pair scipy (the obvious solver), and from the numba solver
    without the batching; both then match with one linear assignment per state.
    """
    from perimeter_defense.learn.datagen import DatagenConfig, label_states, throughput
    from perimeter_defense.learn.features import LABELLED
    from perimeter_defense.sim.payoffs import payoff_matrix
    from perimeter_defense.sim.scenarios import sample_scenario
    from perimeter_defense.sim.solver import solve_pair_scipy

    samples = DATAGEN_SAMPLES if samples is None else samples
    baseline_states = (
        DATAGEN_BASELINE_STATES[_mode(quick)] if baseline_states is None else baseline_states
    )
    repeat = DATAGEN_REPEATS[_mode(quick)]
    n = DATAGEN_TEAM_SIZE
    workers = os.cpu_count() or 1
    throughput(20, n, 1)  # compile or load the kernels

    def best(states: int, processes: int) -> dict[str, float]:
        runs = [throughput(states, n, processes) for _ in range(repeat)]
        return max(runs, key=lambda r: r["demonstrations_per_s"])

    single = best(samples, 1)
    every_core = best(samples * workers, workers)

    # the first states of the single-worker run, drawn as datagen draws them
    config = DatagenConfig(samples=samples, team_size=n, shard_size=samples)
    count = min(10 * baseline_states, samples)
    s = sample_scenario(n, seed=config.scenario_seed(0), games=count, config=config.rules.scenario)
    alive = np.ones((count, n), dtype=bool)
    fast = label_states(s.defenders, s.intruders, alive, alive, s.radius, config)

    def scipy_matrix(d: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.array(
            [
                [
                    solve_pair_scipy(d[i], a[j], s.radius, config.rules.game.speed_ratio)[1]
                    for j in range(a.shape[0])
                ]
                for i in range(d.shape[0])
            ]
        )

    def numba_matrix(d: np.ndarray, a: np.ndarray) -> np.ndarray:
        return payoff_matrix(d, a, s.radius, config.rules.game.speed_ratio)

    figures: Figures = {
        "team_size": n,
        "workers": workers,
        "states_1_worker": single["states"],
        "demonstrations_1_worker": single["demonstrations"],
        "demonstrations_per_state": single["demonstrations"] / single["states"],
        "demonstrations_per_s_1_worker": single["demonstrations_per_s"],
        "states_all_cores": every_core["states"],
        "demonstrations_per_s_all_cores": every_core["demonstrations_per_s"],
        "projected_10M_s_1_worker": PAPER_DEMONSTRATIONS / single["demonstrations_per_s"],
        "projected_10M_s_all_cores": PAPER_DEMONSTRATIONS / every_core["demonstrations_per_s"],
    }
    for name, matrix, states in (
        ("scipy", scipy_matrix, min(baseline_states, count)),
        ("per_state", numba_matrix, count),
    ):
        start = time.perf_counter()
        label, status = _label_state_by_state(
            s.defenders[:states], s.intruders[:states], s.radius, config, matrix
        )
        seconds = time.perf_counter() - start
        per_s = float((status == LABELLED).sum()) / seconds
        figures[f"baseline_{name}_states"] = states
        figures[f"baseline_{name}_demonstrations_per_s"] = per_s
        # one worker against one core: the baselines do not write files, so this is a floor
        figures[f"speedup_vs_{name}_loop"] = single["demonstrations_per_s"] / per_s
        # accuracy beside speed: the same labels as the batched labelling
        figures[f"baseline_{name}_labels_agree"] = float(
            np.mean((label == fast["label"][:states]) & (status == fast["status"][:states]))
        )
    return figures


def _sweep_projection(measured: dict[str, list[tuple[int, float]]]) -> tuple[int, float]:
    """Projected one-core seconds of the paper's sweep (:class:`evaluation.EvaluationConfig`
    defaults: every paper policy x sizes 2..100 x 10 trials) from cells measured at two sizes;
    returns ``(cells, seconds)``.

    Model: a game lasts in proportion to the dome radius ``sqrt(N / 10)`` and each step costs
    ``a + b (2 N + N^2 / 10)`` (agents plus pairs, as :attr:`evaluation.Cell.cost`); ``a``
    and ``b`` are fitted per measured policy. Policies not measured take the time of the one
    that re-plans as often: mlp and random that of gnn (every step), greedy that of expert.
    """
    from perimeter_defense.experiments.evaluation import EvaluationConfig, make_cells

    def work(n: int) -> float:
        return 2 * n + n * n / 10

    fits = {}
    for policy, points in measured.items():
        (n1, t1), (n2, t2) = sorted(points)
        y1, y2 = t1 / np.sqrt(n1 / 10), t2 / np.sqrt(n2 / 10)
        b = max((y2 - y1) / (work(n2) - work(n1)), 0.0)
        fits[policy] = (max(y1 - b * work(n1), 0.0), b)
    proxy = {
        "mlp": "gnn",
        "gnn-paper": "gnn",
        "mlp-paper": "gnn",
        "random": "gnn",
        "greedy": "expert",
    }
    cells = make_cells(EvaluationConfig())
    total = 0.0
    for cell in cells:
        a, b = fits[cell.policy if cell.policy in fits else proxy[cell.policy]]
        total += np.sqrt(cell.team_size / 10) * (a + b * work(cell.team_size))
    return len(cells), float(total)


def evaluation_section(quick: bool, team_size: int | None = None) -> Figures:
    """Wall-clock of one evaluation cell (one seeded game, policy loading included): gnn, and
    the expert at its default re-planning interval against re-planning every step.

    The full mode also projects the paper's whole sweep (one core) from the same
    cells at N = 20 and N = 100 (see :func:`_sweep_projection`).
    """
    from perimeter_defense.experiments.evaluation import (
        Cell,
        run_cell,
        warm_up,
    )
    from perimeter_defense.policies.registry import policy_spec

    n = EVALUATION_SIZE[_mode(quick)] if team_size is None else team_size
    every = policy_spec("expert").replan_every
    warm_up()
    run_cell(Cell.make("gnn", 3, 0, t_max=0.05))  # load torch and the network once

    def wall(cell: Cell) -> tuple[float, dict]:
        row = run_cell(cell)
        return row["wall_clock"], row

    gnn_s, gnn = wall(Cell.make("gnn", n, 0))
    expert_s, expert = wall(Cell.make("expert", n, 0, replan_every=every))
    baseline_s, baseline = wall(Cell.make("expert", n, 0, replan_every=1))
    figures: Figures = {
        "team_size": n,
        "gnn_cell_s": gnn_s,
        "gnn_steps": gnn["steps"],
        "expert_replan_every": every,
        "expert_cell_s": expert_s,
        "expert_steps": expert["steps"],
        "expert_every_step_cell_s": baseline_s,
        "expert_speedup_vs_every_step": baseline_s / expert_s,
        # accuracy beside speed: re-planning less often must not change the game
        "expert_same_captures_as_every_step": float(expert["captures"] == baseline["captures"]),
        "gnn_cell_vs_expert_cell": gnn_s / expert_s,
    }
    small = 20
    if not quick and n != small:
        measured = {
            "gnn": [(n, gnn_s), (small, wall(Cell.make("gnn", small, 0))[0])],
            "expert": [
                (n, expert_s),
                (small, wall(Cell.make("expert", small, 0, replan_every=every))[0]),
            ],
        }
        cells, seconds = _sweep_projection(measured)
        figures["projected_sweep_cells"] = cells
        figures["projected_sweep_s_one_core"] = seconds
    return figures
