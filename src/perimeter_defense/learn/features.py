"""Learning inputs built from a defender's perception (rules section 5, paper section 3.2).

Every quantity here is local: a defender sees its ``N_A^f`` candidate intruders and the
relative positions of its ``N_D^f`` communication neighbours, nothing else. The features are
chosen so that one network serves every team size:

- intruder distances are divided by the dome radius ``R``: the paper's scenarios scale the
  arena with ``R = sqrt(N / N_def)``, so ``r / R`` has the same distribution at every ``N``;
- relative azimuths ``psi_A - psi_D`` and the elevation ``phi_D`` are angles in radians, already
  free of any length scale;
- neighbour offsets are divided by the communication range ``r_c``: the density of defenders on
  the dome, ``N / (2 pi R^2)``, does not change with ``N``, so offsets over ``r_c`` keep their
  distribution too;
- the optional 4th intruder feature, the candidate's payoff ``p*`` over ``R`` (``p*`` is a time
  and ``R / v`` the time scale of the game), is computed by the defender from its own position
  and the intruder's alone.

The learning target of a defender is the expert's choice (paper eq. 5) written as a candidate
slot, ``-1`` when the expert gives it no target or picks an intruder it does not perceive; such
defenders are masked out of the loss.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.perception import Observation, PerceptionConfig, observe
from perimeter_defense.sim.solver import solve_pairs
from perimeter_defense.sim.spatial import normalised_shift

#: Status of a defender in a demonstration.
LABELLED, NO_TARGET, NOT_A_CANDIDATE, DEAD = 0, 1, 2, 3

#: Payoffs over R are clipped to this magnitude, so a far intruder cannot blow up the inputs.
PAYOFF_CLIP = 10.0


@dataclass(frozen=True)
class FeatureConfig:
    """Which inputs the network sees."""

    payoff_feature: bool = True
    """Add each candidate's payoff p*/R as a 4th intruder feature (positions only if False)."""

    @property
    def intruder_channels(self) -> int:
        """Features per candidate slot."""
        return 4 if self.payoff_feature else 3


def input_dim(n_candidates: int, n_neighbours: int, config: FeatureConfig) -> int:
    """Length of one defender's input vector (features, then the slot masks)."""
    return n_candidates * (config.intruder_channels + 1) + n_neighbours * 4


def candidate_payoffs(observation: Observation, payoffs: np.ndarray, radius: float) -> np.ndarray:
    """Payoff of each candidate slot over ``R``, clipped to ``+-PAYOFF_CLIP``, ``0`` on empty slots.

    Shapes:
        payoffs ``(B, N, M)`` (``+inf`` for dead pairs) -> ``(B, N, F_A)`` float32.
    """
    cand = observation.candidates
    if payoffs.shape[-1] == 0:
        return np.zeros(cand.shape, dtype=np.float32)
    gathered = np.take_along_axis(payoffs, np.maximum(cand, 0), axis=-1) / radius
    gathered = np.clip(
        np.nan_to_num(gathered, posinf=PAYOFF_CLIP, neginf=-PAYOFF_CLIP), -PAYOFF_CLIP, PAYOFF_CLIP
    )
    return np.where(observation.candidate_mask, gathered, 0.0).astype(np.float32)


def local_candidate_payoffs(
    observation: Observation,
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    speed_ratio: float = 1.0,
) -> np.ndarray:
    """What each defender computes on board: the payoff of its candidates alone, over ``R``.

    Equal to :func:`candidate_payoffs` of the full payoff matrix, at ``F_A`` pairs per defender
    instead of ``M``.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)`` -> ``(B, N, F_A)`` float32.
    """

    cand, mask = observation.candidates, observation.candidate_mask
    out = np.zeros(cand.shape, dtype=np.float32)
    b, i, k = np.nonzero(mask)
    if b.size:
        _, p = solve_pairs(
            defenders[b, i], intruders[b, cand[b, i, k]], radius, speed_ratio, validate=False
        )
        out[b, i, k] = np.clip(p / radius, -PAYOFF_CLIP, PAYOFF_CLIP)
    return out


def intruder_block(observation: Observation, slot_payoffs: np.ndarray) -> np.ndarray:
    """The four stored intruder channels ``[psi_A - psi_D, phi_D, r / R, p* / R]``.

    Shapes:
        slot_payoffs ``(B, N, F_A)`` -> ``(B, N, F_A, 4)`` float32.
    """
    return np.concatenate(
        [
            observation.intruder_features.astype(np.float32),
            slot_payoffs[..., None].astype(np.float32),
        ],
        axis=-1,
    )


def assemble_inputs(
    intruders: np.ndarray,
    candidate_mask: np.ndarray,
    neighbours: np.ndarray,
    neighbour_mask: np.ndarray,
    config: FeatureConfig,
) -> np.ndarray:
    """One flat input vector per defender.

    Args:
        intruders: stored intruder channels (at least ``config.intruder_channels`` of them).
        candidate_mask: slot holds an intruder.
        neighbours: neighbour offsets over ``r_c``.
        neighbour_mask: neighbour slot holds a defender.

    Shapes:
        intruders ``(..., F_A, C)``, candidate_mask ``(..., F_A)``, neighbours ``(..., F_D, 3)``,
        neighbour_mask ``(..., F_D)`` -> ``(..., input_dim)`` float32.
    """
    c = config.intruder_channels
    if intruders.shape[-1] < c:
        raise PerimeterDefenseError(
            f"the inputs need {c} intruder channels; the data holds {intruders.shape[-1]}"
        )
    lead = intruders.shape[:-2]
    parts = [
        intruders[..., :c].reshape(*lead, -1),
        candidate_mask.reshape(*lead, -1),  # masks tell an empty slot from a real zero
        neighbours.reshape(*lead, -1),
        neighbour_mask.reshape(*lead, -1),
    ]
    return np.concatenate([p.astype(np.float32) for p in parts], axis=-1)


@dataclass
class LearningInputs:
    """Everything the network reads for a batch of games.

    Shapes:
        x: ``(B, N, input_dim)`` float32; candidate_mask: ``(B, N, F_A)`` bool;
        shift: ``(B, N, N)`` float32, the graph shift operator ``S`` (for a team above
        ``SPARSE_GRAPH_ABOVE``, a sparse ``(B N, B N)`` float32 matrix); alive: ``(B, N)`` bool.
    """

    x: np.ndarray
    candidate_mask: np.ndarray
    shift: Any
    alive: np.ndarray


def learning_inputs(
    observation: Observation,
    radius: float,
    payoffs: np.ndarray | None,
    defender_alive: np.ndarray,
    config: FeatureConfig = FeatureConfig(),
    slot_payoffs: np.ndarray | None = None,
    lengths: str = "radius",
) -> LearningInputs:
    """Network inputs from a perception.

    Args:
        observation: perception of every defender.
        radius: dome radius ``R``.
        payoffs: ``(B, N, M)`` payoffs of every pair; with ``config.payoff_feature`` this or
            ``slot_payoffs`` is needed.
        defender_alive: ``(B, N)``.
        config: which features.
        slot_payoffs: ``(B, N, F_A)`` candidate payoffs over ``R`` (see
            :func:`local_candidate_payoffs`), instead of ``payoffs``.
        lengths: ``radius`` (``r / R``, ``p* / R``) or ``metres`` (``r`` and ``p*`` as the
            paper gives them, section 3.2); the two agree at ``R = 1``, where the paper's
            networks are trained (N = 10).
    """
    if config.payoff_feature:
        if slot_payoffs is not None:
            slot_p = slot_payoffs
        elif payoffs is None:
            raise PerimeterDefenseError("the payoff feature needs the payoffs")
        else:
            slot_p = candidate_payoffs(observation, payoffs, radius)
    else:
        slot_p = np.zeros(observation.candidates.shape, dtype=np.float32)
    block = intruder_block(observation, slot_p)
    if lengths == "metres":
        block[..., 2:4] *= radius
    elif lengths != "radius":
        raise PerimeterDefenseError(f"lengths must be radius or metres; got {lengths!r}")
    x = assemble_inputs(
        block,
        observation.candidate_mask,
        observation.defender_features,
        observation.neighbour_mask,
        config,
    )
    # a large team's shift stays sparse (B N, B N): no N x N array (see Observation.compact)
    shift = (
        observation.shift_graph.astype(np.float32)
        if observation.compact
        else observation.shift.astype(np.float32)
    )
    return LearningInputs(x, observation.candidate_mask.copy(), shift, defender_alive.copy())


def expert_slots(
    observation: Observation, targets: np.ndarray, defender_alive: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The expert's target of each defender as a candidate slot.

    Args:
        observation: perception.
        targets: ``(B, N)`` expert target intruder, ``-1`` for none.
        defender_alive: ``(B, N)``.

    Returns:
        ``(label, status)``, both ``(B, N)`` int8: the slot holding the expert's target or
        ``-1``, and ``LABELLED``, ``NO_TARGET``, ``NOT_A_CANDIDATE`` or ``DEAD``.
    """
    hit = observation.candidate_mask & (observation.candidates == targets[..., None])
    found = hit.any(axis=-1)
    label = np.where(found, np.argmax(hit, axis=-1), -1).astype(np.int8)
    status = np.full(targets.shape, LABELLED, dtype=np.int8)
    status[(targets >= 0) & ~found] = NOT_A_CANDIDATE
    status[targets < 0] = NO_TARGET
    status[~defender_alive] = DEAD
    label[status != LABELLED] = -1
    return label, status


def shift_from_neighbours(neighbour_index: np.ndarray, neighbour_mask: np.ndarray) -> np.ndarray:
    """The graph shift operator rebuilt from the kept neighbours, as perception builds it.

    The adjacency is symmetrised (an edge if either end keeps the other) and normalised as
    ``D^-1/2 A D^-1/2``, so its eigenvalues lie in ``[-1, 1]`` and ``S^k X`` stays bounded
    whatever the team size.

    Shapes:
        neighbour_index ``(B, N, F_D)`` int, neighbour_mask ``(B, N, F_D)``
        -> ``(B, N, N)`` float32.
    """
    b, n, _ = neighbour_index.shape
    adjacency = np.zeros((b, n, n), dtype=np.float32)
    bi, ni, ki = np.nonzero(neighbour_mask)
    adjacency[bi, ni, neighbour_index[bi, ni, ki]] = 1.0
    adjacency = np.maximum(adjacency, np.swapaxes(adjacency, 1, 2))
    return normalised_shift(adjacency).astype(np.float32)


def perceive_as(game: Game, perception: PerceptionConfig) -> Observation:
    """What the defenders of ``game`` perceive under ``perception`` (a network's own counts
    and range): the game's cached observation when that is the game's perception, else a
    fresh one."""
    if perception == game.perception_config:
        return game.observation()
    return observe(
        game.defenders,
        game.intruders,
        game.radius,
        game.defender_alive,
        game.intruder_alive,
        perception,
    )
