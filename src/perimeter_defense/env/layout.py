"""Observation arrays of every defender of a batch of games, as ``Dict`` entries or flat vectors.

One function builds the observation of all ``B x N`` defenders at once from a
:class:`~perimeter_defense.sim.perception.Observation`; the PettingZoo environment (``B = 1``)
and the batched environment share it, so both observation types agree entry for entry.

Flat layout (``observation_type="flat"``), ``float32``, in this order:

=================  ==============  ===============================================
entry              length          content
=================  ==============  ===============================================
``intruders``      ``3 N_A^f``     per slot ``[wrap(psi_A - psi_D), phi_D, r / R]``
``intruder_mask``  ``N_A^f``       1 where the slot holds an intruder
``target_mask``    ``N_A^f``       only with ``observe_target``: 1 at the defender's current
                                   target (the intruder it chased in the last step)
``payoffs``        ``2 N_A^f``     only with ``observe_payoff``: per slot ``[p* / R,
                                   wrap(theta* - psi_D)]``, the pair's payoff (paper eq. 3,
                                   negative: the defender gets there first) and optimal
                                   breaching azimuth, solved on board from the two positions
``defenders``      ``3 N_D^f``     per neighbour slot, the 3-D offset over ``r_c``
``defender_mask``  ``N_D^f``       1 where the neighbour slot holds a defender
``action_mask``    ``N_A^f + 1``   discrete only: the usable actions (hold last)
=================  ==============  ===============================================

An intruder that is an agent (``agents="intruders"`` or ``"both"``) observes, in this order:

===================  ==========  ====================================================
entry                length      content
===================  ==========  ====================================================
``position``         1           its own ``r / R``
``defenders``        ``3 K``     per nearest alive defender ``[wrap(psi_D - psi_A),
                                 phi_D, d / R]`` (``d``: 3-D distance), nearest first
``defender_mask``    ``K``       1 where the slot holds a defender
``action_mask``      ``A``       discrete only: all ones (every breaching point is legal)
===================  ==========  ====================================================

``K`` is ``intruder_observed_defenders`` and ``A`` is ``intruder_actions``.

:func:`flat_layout` gives the slice of each entry; the action mask is the last ``N_A^f + 1``
entries, so a masked policy can read it back from the vector as well as from ``infos``.
"""

from __future__ import annotations

import numpy as np

from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.perception import Observation, PerceptionConfig
from perimeter_defense.sim.solver import solve_pairs

OBSERVATION_TYPES = ("dict", "flat")

#: A perception: :class:`~perimeter_defense.sim.perception.Observation`, whole or its
#: per-defender arrays alone (the environments' kernel).
Perceived = Observation


#: Largest ``|p* / R|`` in the ``payoffs`` entry: farther pairs read as this far.
PAYOFF_CLIP = 10.0


def entry_shapes(
    perception: PerceptionConfig, discrete: bool, target: bool = False, payoff: bool = False
) -> dict[str, tuple[int, ...]]:
    """Shape of each ``Dict`` entry of one defender's observation, in flat-layout order."""
    fa, fd = perception.n_intruder_features, perception.n_defender_features
    shapes: dict[str, tuple[int, ...]] = {"intruders": (fa, 3), "intruder_mask": (fa,)}
    if target:
        shapes["target_mask"] = (fa,)
    if payoff:
        shapes["payoffs"] = (fa, 2)
    shapes["defenders"] = (fd, 3)
    shapes["defender_mask"] = (fd,)
    if discrete:
        shapes["action_mask"] = (fa + 1,)
    return shapes


def flat_layout(
    perception: PerceptionConfig, discrete: bool, target: bool = False, payoff: bool = False
) -> dict[str, slice]:
    """Slice of each entry in the flat observation vector (see the module docstring)."""
    out, start = {}, 0
    for name, shape in entry_shapes(perception, discrete, target, payoff).items():
        size = int(np.prod(shape))
        out[name] = slice(start, start + size)
        start += size
    return out


def flat_size(
    perception: PerceptionConfig, discrete: bool, target: bool = False, payoff: bool = False
) -> int:
    """Length of the flat observation vector."""
    layout = flat_layout(perception, discrete, target, payoff)
    return max((s.stop for s in layout.values()), default=0)


def flat_bounds(
    perception: PerceptionConfig, discrete: bool, target: bool = False, payoff: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """``low`` and ``high`` of the flat ``Box``."""
    layout = flat_layout(perception, discrete, target, payoff)
    size = flat_size(perception, discrete, target, payoff)
    low = np.zeros(size, dtype=np.float32)
    high = np.ones(size, dtype=np.float32)
    fa = perception.n_intruder_features
    intr = layout["intruders"]
    low[intr] = np.tile(np.array([-np.pi, 0.0, 0.0], dtype=np.float32), fa)
    high[intr] = np.tile(np.array([np.pi, np.pi / 2, np.inf], dtype=np.float32), fa)
    low[layout["defenders"]] = -1.0
    if payoff:
        low[layout["payoffs"]] = np.tile(np.array([-PAYOFF_CLIP, -np.pi], np.float32), fa)
        high[layout["payoffs"]] = np.tile(np.array([PAYOFF_CLIP, np.pi], np.float32), fa)
    return low, high


def observation_arrays(
    obs: Perceived,
    discrete: bool,
    targets: np.ndarray | None = None,
    payoffs: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """``Dict`` entries of every defender: arrays ``(B, N, ...)``; ``float32`` and ``int8``.

    ``targets``: ``(B, N)`` each defender's current target (``-1``), for ``target_mask``;
    ``payoffs``: ``(B, N, N_A^f, 2)`` from :func:`candidate_payoffs`, for ``payoffs``.
    """
    features = obs.intruder_features.astype(np.float32)
    np.clip(features[..., 0], -np.pi, np.pi, out=features[..., 0])
    mask = obs.candidate_mask
    out: dict[str, np.ndarray] = {"intruders": features, "intruder_mask": mask.astype(np.int8)}
    if targets is not None:
        hit = mask & (obs.candidates == targets[..., None]) & (targets[..., None] >= 0)
        out["target_mask"] = hit.astype(np.int8)
    if payoffs is not None:
        out["payoffs"] = payoffs.astype(np.float32)
    out["defenders"] = np.clip(obs.defender_features, -1.0, 1.0).astype(np.float32)
    out["defender_mask"] = obs.neighbour_mask.astype(np.int8)
    if discrete:
        out["action_mask"] = action_mask(obs).astype(np.int8)
    return out


def candidate_payoffs(
    obs: Perceived,
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    speed_ratio: float,
) -> np.ndarray:
    """``(B, N, N_A^f, 2)``: each candidate pair's ``[p* / R, wrap(theta* - psi_D)]``.

    What a defender computes on board from its own position and a candidate's (paper eq. 3,
    :func:`~perimeter_defense.sim.solver.solve_pairs`); empty slots read zeros.
    """
    mask = obs.candidate_mask
    out = np.zeros(mask.shape + (2,), dtype=np.float32)
    bb, ii, kk = np.nonzero(mask)
    if bb.size:
        aim, p = solve_pairs(
            defenders[bb, ii],
            intruders[bb, obs.candidates[bb, ii, kk]],
            radius,
            speed_ratio,
            validate=False,
        )
        out[bb, ii, kk, 0] = np.clip(p / radius, -PAYOFF_CLIP, PAYOFF_CLIP)
        out[bb, ii, kk, 1] = wrap_angle(aim - defenders[bb, ii, 0])
    return out


def action_mask(obs: Perceived) -> np.ndarray:
    """``(B, N, N_A^f + 1)`` bool: slots that hold an intruder, and hold (always allowed)."""
    mask = obs.candidate_mask
    hold = np.ones(mask.shape[:-1] + (1,), dtype=bool)
    return np.concatenate([mask, hold], axis=-1)


def flatten(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """Concatenate :func:`observation_arrays` into ``(B, N, D)`` ``float32`` vectors."""
    parts = [a.reshape(a.shape[:2] + (-1,)) for a in arrays.values()]
    return np.concatenate(parts, axis=-1, dtype=np.float32)


def intruder_entry_shapes(
    n_defenders_seen: int, n_actions: int, discrete: bool
) -> dict[str, tuple[int, ...]]:
    """Shape of each ``Dict`` entry of one intruder's observation, in flat-layout order."""
    shapes: dict[str, tuple[int, ...]] = {
        "position": (1,),
        "defenders": (n_defenders_seen, 3),
        "defender_mask": (n_defenders_seen,),
    }
    if discrete:
        shapes["action_mask"] = (n_actions,)
    return shapes


def intruder_flat_bounds(
    n_defenders_seen: int, n_actions: int, discrete: bool
) -> tuple[np.ndarray, np.ndarray]:
    """``low`` and ``high`` of an intruder's flat ``Box``."""
    shapes = intruder_entry_shapes(n_defenders_seen, n_actions, discrete)
    size = sum(int(np.prod(s)) for s in shapes.values())
    low = np.zeros(size, dtype=np.float32)
    high = np.ones(size, dtype=np.float32)
    high[0] = np.inf
    part = slice(1, 1 + 3 * n_defenders_seen)
    low[part] = np.tile(np.array([-np.pi, 0.0, 0.0], dtype=np.float32), n_defenders_seen)
    high[part] = np.tile(np.array([np.pi, np.pi / 2, np.inf], dtype=np.float32), n_defenders_seen)
    return low, high


def intruder_arrays(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    n_defenders_seen: int,
    n_actions: int,
    discrete: bool,
) -> dict[str, np.ndarray]:
    """``Dict`` entries of every intruder (see the module docstring): arrays ``(B, M, ...)``.

    A captured or arrived intruder sees nothing (zeros).
    """
    b, m = intruder_alive.shape
    n = defenders.shape[1]
    k = n_defenders_seen
    psi_a = np.arctan2(intruders[..., 1], intruders[..., 0])
    rho = np.hypot(intruders[..., 0], intruders[..., 1]) / radius
    cos_phi = np.cos(defenders[..., 1])
    xyz = radius * np.stack(
        [
            cos_phi * np.cos(defenders[..., 0]),
            cos_phi * np.sin(defenders[..., 0]),
            np.sin(defenders[..., 1]),
        ],
        axis=-1,
    )
    offset = xyz[:, None, :, :2] - intruders[:, :, None, :]  # (B, M, N, 2)
    dist = np.sqrt((offset**2).sum(-1) + xyz[:, None, :, 2] ** 2)
    pair = intruder_alive[:, :, None] & defender_alive[:, None, :]
    dist = np.where(pair, dist, np.inf)
    seen = np.zeros((b, m, k, 3), dtype=np.float32)
    mask = np.zeros((b, m, k), dtype=np.int8)
    kk = min(k, n)
    if kk > 0:
        nearest = np.argsort(dist, axis=-1, kind="stable")[..., :kk]
        valid = np.take_along_axis(dist, nearest, -1) < np.inf
        bi = np.arange(b)[:, None, None]
        rel = np.pi - np.mod(np.pi - (defenders[..., 0][bi, nearest] - psi_a[..., None]), 2 * np.pi)
        slot = np.stack(
            [
                rel,
                defenders[..., 1][bi, nearest],
                np.take_along_axis(dist, nearest, -1) / radius,
            ],
            axis=-1,
        )
        seen[:, :, :kk] = np.where(valid[..., None], slot, 0.0)
        mask[:, :, :kk] = valid
    out: dict[str, np.ndarray] = {
        "position": np.where(intruder_alive, rho, 0.0)[..., None].astype(np.float32),
        "defenders": seen,
        "defender_mask": mask,
    }
    if discrete:
        out["action_mask"] = np.ones((b, m, n_actions), dtype=np.int8)
    return out


def intruder_headings(
    intruders: np.ndarray, radius: float, actions: np.ndarray, n_actions: int, discrete: bool
) -> np.ndarray:
    """``(B, M)`` absolute azimuth of the breaching point each intruder's action names.

    Discrete action ``k`` of ``A``: the point at ``psi_A + (2 k / (A - 1) - 1) arccos(R / r)``,
    evenly spread over the arc the intruder reaches in a straight line (``A = 1``: straight
    at the dome). Continuous: the breaching angle relative to the intruder's own azimuth.
    """
    psi_a = np.arctan2(intruders[..., 1], intruders[..., 0])
    if discrete:
        rho = np.maximum(np.hypot(intruders[..., 0], intruders[..., 1]) / radius, 1.0)
        half = np.arccos(1.0 / rho)
        frac = 2.0 * actions / max(n_actions - 1, 1) - 1.0 if n_actions > 1 else 0.0 * actions
        offset = frac * half
    else:
        offset = actions
    return np.pi - np.mod(np.pi - (psi_a + offset), 2 * np.pi)
