"""The learned coordination policies ``gnn`` and ``mlp``: each defender takes the argmax of
:class:`~perimeter_defense.learn.coordination.CoordinationNetwork`'s logits over its candidates
(or hold), at the network's decision rate, or a sample of their softmax kept for the game
(``temperature``, :mod:`~perimeter_defense.policies.sampling`). No hand-written rule decides.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from perimeter_defense.errors import PerimeterDefenseError, check_number
from perimeter_defense.learn.coordination import CoordinationNetwork, load_coord
from perimeter_defense.learn.coordination_inputs import CoordInputs, coord_inputs
from perimeter_defense.learn.paths import default_checkpoint
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.sampling import candidate_gumbel
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.perception import Observation


class CoordinationPolicy(Policy):
    """Each defender takes the argmax of the network's logits (a candidate or hold), or a
    sample of their softmax.

    Args:
        checkpoint: coordination checkpoint (default the shipped ``pretrained/gnn.pt``).
        allow_hold: let the network's hold logit win (default False: a defender with candidates
            pursues its best one; holding measured worse in closed loop, see the ablation
            table in the documentation).
        commit: keep a winning pursuit (ablation only; default False).
        threads: PyTorch intra-op threads (None: leave PyTorch's setting).
        decide_every: the network runs at most once every this many steps, its decision
            rate (default: the game's ``replan_every``; 10 steps is 10 Hz at ``dt = 0.01``).
            Asked again before that (after a capture or an intrusion), each defender takes
            the argmax of its last logits over the candidates still alive: the network's
            own ranking, no new message rounds.
        temperature: 0 (default) takes the argmax; above 0, each defender takes a sample of
            ``softmax(logits / temperature)`` drawn with its own noise for each intruder,
            fixed for the game (:mod:`~perimeter_defense.policies.sampling`), so a decision
            is kept while the logits hold and defenders that rank alike split between alike
            intruders. Nothing is exchanged for it.
        network: play this network, held in memory (a training run's), instead of loading
            ``checkpoint``.
    """

    name = "gnn"

    def __init__(
        self,
        checkpoint: str | os.PathLike | None = None,
        allow_hold: bool = False,
        commit: bool = False,
        threads: int | None = 1,
        decide_every: int | None = None,
        temperature: float = 0.0,
        network: CoordinationNetwork | None = None,
    ) -> None:
        temperature = check_number("temperature", temperature)
        if decide_every is not None and (
            isinstance(decide_every, bool) or not isinstance(decide_every, int) or decide_every < 1
        ):
            raise PerimeterDefenseError(
                f"decide_every must be an integer >= 1; got {decide_every!r}"
            )
        if threads is not None:
            torch.set_num_threads(threads)
        if network is not None:
            self.model, self.checkpoint = network, Path("<in memory>")
            self.meta: dict = {}
        else:
            path = Path(checkpoint) if checkpoint is not None else default_checkpoint("gnn")
            self.model, self.meta = load_coord(path)
            self.checkpoint = path
        self.allow_hold = allow_hold
        self.commit = commit
        self.decide_every = decide_every
        self.temperature = temperature
        self._noise_key = 0
        self.previous: np.ndarray | None = None
        self._last: tuple[np.ndarray, np.ndarray, int] | None = None

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        super().reset(game, rng)
        self.previous = None
        self._last = None
        if self.temperature > 0:  # drawn only when used: the argmax plays as it always has
            self._noise_key = int(rng.integers(2**63))

    def inputs(self, game: Game) -> tuple[CoordInputs, Observation]:
        """The network's inputs on this game, as its checkpoint says to build them."""
        cfg = self.model.config
        return coord_inputs(
            game,
            self.previous,
            cfg.n_candidates,
            cfg.lengths,
            cfg.breaching_feature,
            cfg.wide,
            cfg.candidates,
        )

    def logits(self, game: Game) -> tuple[np.ndarray, Observation, CoordInputs]:
        inputs, obs = self.inputs(game)
        out = self.model.decide(**inputs.torch())
        return out.numpy(), obs, inputs

    def forward_pass(self, game: Game):
        """A call of the network alone on this game's inputs (for timing)."""
        tensors = self.inputs(game)[0].torch()

        def forward() -> None:
            self.model.decide(**tensors)

        return forward

    def act(self, game: Game) -> np.ndarray:
        if game.defenders.shape[1] == 0 or game.intruders.shape[1] == 0:
            return np.full(game.defender_alive.shape, -1, dtype=np.int64)  # nothing to decide
        now = int(game.steps.max())
        every = self.decide_every or game.config.replan_every
        if every > 1 and self._last is not None and now - self._last[2] < every:
            stored, candidates, _ = self._last
            b, n, f = candidates.shape
            alive = (candidates >= 0) & game.intruder_alive[
                np.arange(b)[:, None, None], np.maximum(candidates, 0)
            ]
            cmask = alive.reshape(b * n, f)
            logits = stored.copy()  # the stored logits serve until the next decision
            logits[:, :f][~cmask] = -np.inf
        else:
            stored, obs, inputs = self.logits(game)
            candidates = obs.candidates
            b, n, f = candidates.shape
            cmask = inputs.cmask
            if self.commit and self.previous is not None:
                keep = (inputs.cand[..., 6] > 0) & (inputs.cand[..., 3] < 0)
                stored[:, :f][keep] += 1e6
            self._last = (stored, candidates, now)
            logits = stored.copy()
        if not self.allow_hold:
            logits[cmask.any(-1), f] = -np.inf
        if self.temperature > 0:  # argmax(s + T g), g Gumbel: a sample of softmax(s / T)
            noise = candidate_gumbel(self._noise_key, candidates)
            logits[:, :f] += self.temperature * noise.reshape(b * n, f)
        choice = logits.argmax(-1).reshape(b, n)
        slot = np.minimum(choice, f - 1)
        targets = np.take_along_axis(candidates, slot[..., None], -1)[..., 0]
        targets = np.where((choice < f) & game.defender_alive, targets, -1).astype(np.int64)
        self.previous = targets
        return targets


class NoCommunicationPolicy(CoordinationPolicy):
    """``mlp``: the same learned policy without communication (no message rounds), trained by
    the same DAgger recipe (``perimeter-defense dagger --no-messages``)."""

    name = "mlp"

    def __init__(self, checkpoint: str | os.PathLike | None = None, **options: Any) -> None:
        """As :class:`CoordinationPolicy`; the default checkpoint is the shipped ``mlp.pt``."""
        super().__init__(checkpoint or default_checkpoint("mlp"), **options)
        if self.model.config.use_messages:
            raise PerimeterDefenseError(
                f"checkpoint {str(self.checkpoint)!r} communicates; mlp needs --no-messages"
            )
