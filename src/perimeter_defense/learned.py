"""Learned policies ``gnn`` and ``mlp`` (GAME.md section 6), registered at import.

Each defender's decision uses only its own perception and, for ``gnn``, what its neighbours
pass along the communication graph over ``K`` hops. By default the checkpoints shipped in
``perimeter_defense/pretrained/`` are loaded; ``checkpoint=`` names another one.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from .errors import PerimeterDefenseError
from .features import FeatureConfig, learning_inputs, local_candidate_payoffs
from .game import Game
from .perception import PerceptionConfig, observe
from .policies import Policy, register_policy
from .training import load_checkpoint

PRETRAINED = Path(__file__).parent / "pretrained"


def default_checkpoint(kind: str) -> Path:
    """The checkpoint shipped for ``kind`` (gnn or mlp)."""
    return PRETRAINED / f"{kind}.pt"


class LearnedPolicy(Policy):
    """Decides from a trained :class:`~perimeter_defense.models.DecisionNetwork`.

    Args:
        checkpoint: checkpoint file; default the shipped one of this kind.
    """

    kind = "gnn"

    def __init__(self, checkpoint: str | os.PathLike | None = None) -> None:
        path = Path(checkpoint) if checkpoint is not None else default_checkpoint(self.kind)
        if checkpoint is None and not path.exists():
            raise PerimeterDefenseError(
                f"no shipped {self.kind} checkpoint at {str(path)!r}; pass checkpoint="
            )
        self.model, meta = load_checkpoint(path)
        if meta["model_config"]["kind"] != self.kind:
            raise PerimeterDefenseError(
                f"checkpoint {str(path)!r} holds a {meta['model_config']['kind']} network, "
                f"not {self.kind}"
            )
        self.checkpoint = path
        self.features = FeatureConfig(**meta["feature_config"])
        self.sensing = meta["perception"]
        self.name = self.kind

    def _perception(self, game: Game) -> PerceptionConfig:
        """The game's perception with the counts and range the network was trained with."""
        return replace(game.perception_config,
                       n_intruder_features=self.sensing["n_intruder_features"],
                       n_defender_features=self.sensing["n_defender_features"],
                       communication_range=self.sensing["communication_range"])

    def act(self, game: Game) -> np.ndarray:
        perception = self._perception(game)
        if perception == game.perception_config:
            obs = game.observation()
        else:
            obs = observe(game.defenders, game.intruders, game.radius, game.defender_alive,
                          game.intruder_alive, perception)
        slot_p = None
        if self.features.payoff_feature:  # each defender solves its own F_A pairs
            slot_p = local_candidate_payoffs(obs, game.defenders, game.intruders, game.radius,
                                             game.config.speed_ratio)
        inputs = learning_inputs(obs, game.radius, None, game.defender_alive, self.features,
                                 slot_payoffs=slot_p)
        mask = torch.from_numpy(inputs.candidate_mask)
        with torch.inference_mode():
            logits = self.model(torch.from_numpy(inputs.x), torch.from_numpy(inputs.shift), mask)
        slot = logits.argmax(-1).numpy()
        targets = np.take_along_axis(obs.candidates, slot[..., None], -1)[..., 0]
        has = inputs.candidate_mask.any(-1) & game.defender_alive
        return np.where(has, targets, -1).astype(np.int64)


class GNNPolicy(LearnedPolicy):
    """Graph neural network policy: decides from its perception and its K-hop neighbours'."""

    kind = "gnn"


class MLPPolicy(LearnedPolicy):
    """The same network without graph filters: each defender decides alone."""

    kind = "mlp"


register_policy("gnn", GNNPolicy)
register_policy("mlp", MLPPolicy)
