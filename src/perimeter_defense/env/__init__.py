"""Reinforcement-learning environments of the N-vs-M game.

- :func:`parallel_env` / :func:`env`: PettingZoo ``ParallelEnv`` / AEC of one game
  (:mod:`perimeter_defense.env.parallel`).
- :func:`batched_env`: ``B`` games stepped together on NumPy arrays, with partial resets
  (:mod:`perimeter_defense.env.batched`).
- :func:`torchrl_env`: the batched env as a TorchRL ``EnvBase`` with batch size ``[B]``
  (:mod:`perimeter_defense.env.torchrl_batched`, imported only when called: the rest of this
  package stays free of PyTorch).
- :mod:`perimeter_defense.env.benchmarl`: the BenchMARL task (imported on demand, with the
  ``benchmarl`` extra).

The PettingZoo env is a view of a batched env of one game: one engine steps every one of
them. Option ``agents`` makes the defenders, the intruders or both teams the agents.

The batched env needs nothing beyond the base install; the PettingZoo names are imported on
first use and need the ``env`` extra (a missing one is a one-line error naming it).
"""

from __future__ import annotations

import importlib
from typing import Any

from perimeter_defense.env.batched import BatchedEnv, batched_env
from perimeter_defense.env.layout import OBSERVATION_TYPES, flat_layout
from perimeter_defense.env.options import ACTION_TYPES, AGENT_MODES, OPTIONS
from perimeter_defense.errors import MissingExtraError

#: names of the PettingZoo module, loaded when first asked for (``env`` extra)
_PETTINGZOO_NAMES = ("PerimeterDefenseEnv", "env", "parallel_env", "raw_env")


def __getattr__(name: str) -> Any:
    if name not in _PETTINGZOO_NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    try:
        module = importlib.import_module("perimeter_defense.env.parallel")
    except ModuleNotFoundError as exc:
        if exc.name not in ("gymnasium", "pettingzoo"):
            raise
        raise MissingExtraError(f"perimeter_defense.env.{name}", exc.name, "env") from None
    return getattr(module, name)


def torchrl_env(num_envs: int = 64, **options: Any) -> Any:
    """A TorchRL ``EnvBase`` of ``num_envs`` games (``torchrl_batched.PerimeterDefenseTorchRLEnv``).

    Needs the ``rl`` extra (``pip install -e ".[rl]"``); keyword arguments as
    :func:`parallel_env` plus ``device`` and ``seed``.
    """
    try:
        from perimeter_defense.env.torchrl_batched import PerimeterDefenseTorchRLEnv
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] not in ("torch", "torchrl", "tensordict"):
            raise
        raise MissingExtraError("torchrl_env", exc.name.split(".")[0], "rl") from None
    return PerimeterDefenseTorchRLEnv(num_envs=num_envs, **options)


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
