"""Reinforcement-learning environments of the N-vs-M game.

- :func:`parallel_env` / :func:`env`: PettingZoo ``ParallelEnv`` / AEC of one game
  (:mod:`perimeter_defense.env.parallel`).
- :func:`batched_env`: ``B`` games stepped together on NumPy arrays, with partial resets
  (:mod:`perimeter_defense.env.batched`).
- :func:`torchrl_env`: the batched env as a TorchRL ``EnvBase`` with batch size ``[B]``
  (:mod:`perimeter_defense.env_torchrl`, imported only when called: this package stays free
  of PyTorch).
- :mod:`perimeter_defense.env.benchmarl`: the BenchMARL task (imported on demand, with the
  ``benchmarl`` extra).

The PettingZoo env is a view of a batched env of one game: one engine steps every one of
them. Option ``agents`` makes the defenders, the intruders or both teams the agents.
"""

from __future__ import annotations

import importlib
from typing import Any

from perimeter_defense.env.batched import BatchedEnv, batched_env
from perimeter_defense.env.layout import OBSERVATION_TYPES, flat_layout
from perimeter_defense.env.options import ACTION_TYPES, AGENT_MODES, OPTIONS
from perimeter_defense.env.parallel import PerimeterDefenseEnv, env, parallel_env, raw_env


def torchrl_env(num_envs: int = 64, **options: Any) -> Any:
    """A TorchRL ``EnvBase`` of ``num_envs`` games (``env_torchrl.PerimeterDefenseTorchRLEnv``).

    Needs the ``rl`` extra (``pip install -e ".[rl]"``); keyword arguments as
    :func:`parallel_env` plus ``device`` and ``seed``.
    """
    module = importlib.import_module("perimeter_defense.env_torchrl")
    return module.PerimeterDefenseTorchRLEnv(num_envs=num_envs, **options)


__all__ = [
    "ACTION_TYPES",
    "AGENT_MODES",
    "OBSERVATION_TYPES",
    "OPTIONS",
    "BatchedEnv",
    "PerimeterDefenseEnv",
    "batched_env",
    "env",
    "flat_layout",
    "parallel_env",
    "raw_env",
    "torchrl_env",
]
