"""The paper's learned policies ``gnn-paper`` and ``mlp-paper`` (paper section 4).

The graph-filter network (and, for ``mlp-paper``, the same network without graph filters)
trained by ``perimeter-defense train``. Each defender's decision uses only its own perception
and, for the graph filter, what its neighbours pass along the communication graph over ``K``
hops. The learned coordination policies ``gnn`` and ``mlp`` are in :mod:`.coordination`. By
default the checkpoints shipped in ``perimeter_defense/pretrained/`` are loaded;
``checkpoint=`` names another one.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.checkpoint import load_checkpoint
from perimeter_defense.learn.features import (
    FeatureConfig,
    LearningInputs,
    learning_inputs,
    local_candidate_payoffs,
    perceive_as,
)
from perimeter_defense.learn.models import shift_tensor
from perimeter_defense.learn.paths import default_checkpoint
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.negotiation import resolve_conflicts
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.perception import Observation, PerceptionConfig
from perimeter_defense.sim.scenarios import sample_scenario

#: How a defender's choice is restricted by its candidates' payoffs: ``prefer`` the ones it
#: wins (``p* < 0``) when there are any, choose ``only`` among those (else hold), or ``any``.
CATCHABLE_MODES = ("prefer", "only", "any")


class LearnedPolicy(Policy):
    """Decides from a trained :class:`~perimeter_defense.learn.models.DecisionNetwork`.

    The network scores the candidates; the defender then picks the best-scoring one, with two
    rules around that choice, both local:

    - ``catchable``: the expert only assigns pairs the defender wins (``p* < 0``), so by default
      the choice is made among those when the defender has any;
    - ``commit``: a defender keeps its previous target while that intruder is still one of its
      candidates and still a pair it wins, as the random baseline keeps its pick. Without it a
      defender re-deciding every step can switch back and forth between two intruders and
      catch neither; the effect grows with the team size.

    Args:
        checkpoint: checkpoint file; default the shipped one of this kind.
        catchable: ``prefer`` (default), ``only`` or ``any``; see :data:`CATCHABLE_MODES`.
        commit: keep a winning pursuit (default ``True``).
        negotiation_rounds: rounds of announcements with which neighbours settle shared
            targets (:mod:`~perimeter_defense.policies.negotiation`); default ``2 K`` for
            ``gnn`` and ``0`` for ``mlp``, which does not communicate.
        negotiation_reach: hops an announcement travels per round; default ``K``, as far as
            the graph filters see.
        threads: torch threads for the whole process (default 1; ``None`` leaves them).
        lengths: units of the intruder's distance and payoff inputs: ``radius`` (over R,
            default) or ``metres`` (the paper's, section 3.2). The shipped networks are trained
            at N = 10, where R = 1 and both agree; they differ only at other sizes.
    """

    kind = "gnn"
    #: Name of the shipped checkpoint in ``pretrained/``.
    shipped = "gnn-paper"

    def __init__(
        self,
        checkpoint: str | os.PathLike | None = None,
        catchable: str = "prefer",
        commit: bool = True,
        negotiation_rounds: int | None = None,
        negotiation_reach: int | None = None,
        threads: int | None = 1,
        lengths: str = "radius",
    ) -> None:
        if lengths not in ("radius", "metres"):
            raise PerimeterDefenseError(f"lengths must be radius or metres; got {lengths!r}")
        self.lengths = lengths
        if threads is not None:
            # the network is tiny: extra threads only add synchronisation (measured 6 ms vs
            # 80 ms per decision at N = 100 on a busy 2-core machine)
            torch.set_num_threads(threads)
        self.commit = commit
        self.previous: np.ndarray | None = None
        if catchable not in CATCHABLE_MODES:
            raise PerimeterDefenseError(
                f"catchable must be one of {', '.join(CATCHABLE_MODES)}; got {catchable!r}"
            )
        self.catchable = catchable
        path = Path(checkpoint) if checkpoint is not None else default_checkpoint(self.shipped)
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
        hops = max(self.model.config.hops, 1)
        if negotiation_rounds is None:  # the hand protocol is opt-in: policy+negotiate
            negotiation_rounds = 0
        if negotiation_rounds < 0:
            raise PerimeterDefenseError(
                f"negotiation_rounds must be >= 0; got {negotiation_rounds}"
            )
        if negotiation_reach is not None and negotiation_reach < 1:
            raise PerimeterDefenseError(f"negotiation_reach must be >= 1; got {negotiation_reach}")
        self.negotiation_reach = negotiation_reach or hops
        self.negotiation_rounds = negotiation_rounds

    def _perception(self, game: Game) -> PerceptionConfig:
        """The game's perception with the counts and range the network was trained with."""
        return replace(
            game.perception_config,
            n_intruder_features=self.sensing["n_intruder_features"],
            n_defender_features=self.sensing["n_defender_features"],
            communication_range=self.sensing["communication_range"],
        )

    def act(self, game: Game) -> np.ndarray:
        if game.defenders.shape[1] == 0 or game.intruders.shape[1] == 0:
            return np.full(game.defender_alive.shape, -1, dtype=np.int64)  # nothing to decide
        obs, inputs, slot_p = self.inputs(game)
        allowed = inputs.candidate_mask
        if self.catchable != "any" and slot_p is not None:
            # the expert only ever assigns pairs it wins (p* < 0): keep the choice there
            negative = allowed & (slot_p < 0)
            if self.catchable == "only":
                allowed = negative
            else:
                allowed = np.where(negative.any(-1, keepdims=True), negative, allowed)
        mask = torch.from_numpy(allowed)
        with torch.inference_mode():
            logits = self.model(torch.from_numpy(inputs.x), shift_tensor(inputs.shift), mask)
            priority = torch.softmax(logits, -1).numpy().astype(np.float64)
        if self.commit:
            priority = priority + self._winning_pursuits(obs, slot_p)
        slot = resolve_conflicts(
            obs.candidates,
            allowed,
            priority,
            obs.links,
            self.negotiation_rounds,
            self.negotiation_reach,
        )
        targets = np.take_along_axis(obs.candidates, np.maximum(slot, 0)[..., None], -1)[..., 0]
        targets = np.where((slot >= 0) & game.defender_alive, targets, -1).astype(np.int64)
        self.previous = targets
        return targets

    def forward_pass(self, game: Game):
        """A call of the network alone on this game's inputs (for timing)."""
        _, inputs, _ = self.inputs(game)
        x, m = torch.from_numpy(inputs.x), torch.from_numpy(inputs.candidate_mask)
        s = shift_tensor(inputs.shift)

        def forward() -> None:
            with torch.inference_mode():
                self.model(x, s, m)

        return forward

    def inputs(self, game: Game) -> tuple[Observation, LearningInputs, np.ndarray | None]:
        """The policy's own perception of ``game``, the network inputs and the candidates'
        payoffs over ``R`` (``None`` without the payoff feature)."""
        obs = perceive_as(game, self._perception(game))
        slot_p = None
        if self.features.payoff_feature:  # each defender solves its own F_A pairs
            slot_p = local_candidate_payoffs(
                obs, game.defenders, game.intruders, game.radius, game.config.speed_ratio
            )
        inputs = learning_inputs(
            obs,
            game.radius,
            None,
            game.defender_alive,
            self.features,
            slot_payoffs=slot_p,
            lengths=self.lengths,
        )
        return obs, inputs, slot_p

    def _winning_pursuits(self, obs: Observation, slot_p: np.ndarray | None) -> np.ndarray:
        """``1`` on the slot of each defender's previous target while it is still a candidate
        it wins, else ``0``: added to the priorities, it keeps that pursuit first."""
        prev = self.previous
        bonus = np.zeros(obs.candidates.shape)
        if prev is None or prev.shape != obs.candidates.shape[:2]:
            return bonus
        same = obs.candidate_mask & (obs.candidates == prev[..., None]) & (prev[..., None] >= 0)
        if slot_p is not None:
            same &= slot_p < 0
        bonus[same] = 1.0
        return bonus

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        super().reset(game, rng)
        self.previous = None


class GNNPolicy(LearnedPolicy):
    """The paper's graph neural network with this project's local rules (catchable, commit)."""

    kind = "gnn"


class PaperGNNPolicy(GNNPolicy):
    """``gnn-paper``: the paper's method exactly (paper section 4): the graph-filter network
    trained on expert-labelled initial states, and the argmax of its output over the
    candidates at every planning step, with no extra rule (no catchable restriction, no
    commit, no negotiation)."""

    def __init__(
        self,
        checkpoint: str | os.PathLike | None = None,
        threads: int | None = 1,
        lengths: str = "radius",
    ) -> None:
        if checkpoint is None:
            checkpoint = default_checkpoint("gnn-paper")
        super().__init__(
            checkpoint,
            catchable="any",
            commit=False,
            negotiation_rounds=0,
            threads=threads,
            lengths=lengths,
        )
        self.name = "gnn-paper"


class MLPPolicy(LearnedPolicy):
    """The same network without graph filters: each defender decides alone."""

    kind = "mlp"
    shipped = "mlp-paper"


class PaperMLPPolicy(MLPPolicy):
    """``mlp-paper``: the paper's MLP baseline (the network without graph filters), the argmax
    of its output at every planning step, with no extra rule."""

    def __init__(
        self,
        checkpoint: str | os.PathLike | None = None,
        threads: int | None = 1,
        lengths: str = "radius",
    ) -> None:
        super().__init__(
            checkpoint,
            catchable="any",
            commit=False,
            negotiation_rounds=0,
            threads=threads,
            lengths=lengths,
        )
        self.name = "mlp-paper"


def decision_latency(
    kind: str = "gnn",
    team_sizes: tuple[int, ...] = (10, 100, 1000),
    repeats: int = 5,
    checkpoint: str | os.PathLike | None = None,
    seed: int = 0,
) -> dict[int, dict[str, float]]:
    """Median wall-clock time of one decision of a whole team, for the benchmark.

    Returns, per team size, ``act_ms`` (perception, candidate payoffs and the network: one
    game step of the policy) and ``network_ms`` (the network's forward pass alone).
    """
    import time

    from perimeter_defense.policies.registry import make_policy

    options: dict[str, Any] = {"checkpoint": checkpoint} if checkpoint is not None else {}
    # every timed call is a whole decision (the network runs), never a reuse of the last one
    policy = make_policy(kind, decide_every=1, **options)
    out: dict[int, dict[str, float]] = {}
    for n in team_sizes:
        game = Game(sample_scenario(n, seed=seed))
        policy.reset(game, np.random.default_rng(seed))
        act_times, net_times = [], []
        for _ in range(repeats + 1):
            game.clear_cache()  # time the perception too, as in a fresh step
            t0 = time.perf_counter()
            policy.act(game)
            act_times.append(time.perf_counter() - t0)
        forward = policy.forward_pass(game)  # type: ignore[attr-defined]
        for _ in range(repeats + 1):
            t0 = time.perf_counter()
            forward()
            net_times.append(time.perf_counter() - t0)
        out[n] = {
            "act_ms": 1000 * float(np.median(act_times[1:])),
            "network_ms": 1000 * float(np.median(net_times[1:])),
        }
    return out
