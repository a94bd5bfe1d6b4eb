"""Benchmark section of the environments: the batched env against the PettingZoo env.

Both play 10-vs-10 games with uniformly drawn legal discrete actions, finished games drawn
anew, on one core, in the same process, in interleaved turns. An agent-step is one
defender's decision: an env step of ``B`` games of ``N`` defenders counts ``B N``. Every
observation carries the communication graph (the batched env's ``neighbours`` and
``neighbour_mask``, the PettingZoo env's ``infos[agent]["neighbours"]``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from perimeter_defense.experiments.measure import Figures, Section, Target

N = 10
GAMES = 64


class _Single:
    """``parallel_env``, one game, a legal action drawn per agent (the README's loop)."""

    def __init__(self) -> None:
        from perimeter_defense.env import parallel_env

        self.env = parallel_env(n_defenders=N)
        self.rng = np.random.default_rng(0)
        self.observations, _ = self.env.reset(seed=0)

    def run(self, seconds: float) -> tuple[int, float]:
        env, rng = self.env, self.rng
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            if not env.agents:
                self.observations, _ = env.reset()
            obs = self.observations
            actions = {
                a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents
            }
            count += len(actions)
            self.observations, *_ = env.step(actions)
        return count, time.perf_counter() - start


class _Engine:
    """The NumPy :class:`BatchedEnv` (``B = 64``), finished games drawn anew."""

    def __init__(self) -> None:
        from perimeter_defense.env import batched_env

        self.env = batched_env(GAMES, n_defenders=N, observation_type="flat")
        self.rng = np.random.default_rng(0)
        self.env.reset(seed=0)

    def run(self, seconds: float) -> tuple[int, float]:
        env = self.env
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            env.step(env.random_actions(self.rng))
            if env.done.any():
                env.reset_games(env.done)
            steps += 1
        return steps * GAMES * N, time.perf_counter() - start


class _TorchRL:
    """``torchrl_env`` (``B = 64``): ``rand_action`` then ``step_and_maybe_reset``."""

    def __init__(self) -> None:
        from perimeter_defense.env.torchrl_batched import PerimeterDefenseTorchRLEnv

        self.env = PerimeterDefenseTorchRLEnv(num_envs=GAMES, n_defenders=N, seed=0)
        self.td = self.env.reset()

    def run(self, seconds: float) -> tuple[int, float]:
        env = self.env
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            env.rand_action(self.td)
            _, self.td = env.step_and_maybe_reset(self.td)
            steps += 1
        return steps * GAMES * N, time.perf_counter() - start


def env_section(quick: bool) -> Figures:
    """Batched NumPy env (and TorchRL when installed) vs one PettingZoo env, agent-steps/s.

    The three run in turns of a second, several rounds, so a change of machine load hits
    them alike; each figure is its total agent-steps over its total time.
    """
    rounds = 2 if quick else 6
    import torch  # a core dependency; torchrl (the `rl` extra) may be missing

    runners: dict[str, Any] = {"single": _Single(), "engine": _Engine()}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # one core, as the targets say
    try:
        try:
            runners["torchrl"] = _TorchRL()
        except ImportError:
            pass
        for runner in runners.values():
            runner.run(0.2)  # compile or load the kernels, fill the caches
        totals = {name: [0, 0.0, 0.0] for name in runners}
        for _ in range(rounds):
            for name, runner in runners.items():
                cpu = time.process_time()
                count, seconds = runner.run(1.0)
                totals[name][0] += count
                totals[name][1] += seconds
                totals[name][2] += time.process_time() - cpu
    finally:
        torch.set_num_threads(threads)
    # per second of this process's CPU time (one thread: one core's time), so other jobs on a
    # shared machine do not lower the figures; the wall-clock rates are reported beside them
    rate = {name: count / cpu for name, (count, _, cpu) in totals.items()}
    wall = {name: count / seconds for name, (count, seconds, _) in totals.items()}
    batched = rate["engine"]
    figures: Figures = {
        "games": GAMES,
        "defenders": N,
        "single_agent_steps_per_s": rate["single"],
        "batched_agent_steps_per_s": batched,
        "batched_vs_single": batched / rate["single"],
        "single_agent_steps_per_wall_s": wall["single"],
        "batched_agent_steps_per_wall_s": wall["engine"],
        "torchrl_installed": float("torchrl" in rate),
    }
    if "torchrl" in rate:
        figures["torchrl_agent_steps_per_s"] = rate["torchrl"]
        figures["torchrl_vs_single"] = rate["torchrl"] / rate["single"]
        figures["torchrl_agent_steps_per_wall_s"] = wall["torchrl"]
    return figures


#: The section, for :data:`perimeter_defense.experiments.benchmark.SECTIONS`.
SECTION = Section(
    "env",
    f"environments: batched env (B = {GAMES}) vs one PettingZoo env, N = {N}, random legal"
    " actions, graph keys on, agent-steps per second of one core's CPU time",
    env_section,
    (
        Target("batched_agent_steps_per_s", 150_000.0, True, "batched env throughput", "/s"),
        Target("batched_vs_single", 16.0, True, "batched vs single PettingZoo env", "x"),
    ),
)
