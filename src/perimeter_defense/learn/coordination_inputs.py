"""Inputs and labels of the coordination network (:mod:`.coordination`), built without PyTorch.

Each defender describes each of its ``N_A^f`` candidates by ``CAND_CHANNELS`` numbers in its own
frame; lengths are in metres (``lengths="metres"``) or over ``R`` (``lengths="radius"``, the
first networks' inputs). In metres a local situation looks the same at every team size, since
the default scenario keeps the density of agents constant (``R = sqrt(N / 10)``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.features import (
    LABELLED,
    NO_TARGET,
    NOT_A_CANDIDATE,
    PAYOFF_CLIP,
    expert_slots,
    perceive_as,
)
from perimeter_defense.learn.wide_view import WIDE_CHANNELS, wide_view
from perimeter_defense.policies.expert import expert_assignment, heading_geometry, window_mask
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.geometry import dome_to_cartesian, wrap_angle
from perimeter_defense.sim.perception import Observation, perceived, with_candidates
from perimeter_defense.sim.solver import solve_pairs

if TYPE_CHECKING:
    import torch

#: candidate channels: rel. azimuth, elevation, distance, payoff, local x, local y (each a
#: length, see ``LENGTHS``), previous target flag, payoff-negative flag
CAND_CHANNELS = 8
#: ... and, with ``breaching=True``, a 9th: where the pursuit leads, the pair's optimal
#: breaching point (paper eq. 3) as its azimuth from the defender's (an arc length in metres)
BREACHING_CHANNELS = CAND_CHANNELS + 1


def candidate_channels(breaching: bool) -> int:
    """Channels per candidate of a network with or without the breaching-point channel."""
    return BREACHING_CHANNELS if breaching else CAND_CHANNELS


#: Who labels the states: the full matching, each defender matched among its candidates, or
#: the full matching with outside targets turned into the candidate heading the same way.
EXPERT_SEES = ("all", "candidates", "heading", "window")
#: Units of the lengths a network sees: metres (scale-free at the default density) or over R.
LENGTHS = ("metres", "radius")
#: Largest length, in metres, fed to a ``lengths="metres"`` network (the far side of a
#: 1000-agent arena; farther candidates read as this far).
LENGTH_CLIP = 50.0


# --------------------------------------------------------------------------- inputs
@dataclass
class CoordInputs:
    """Flat inputs of ``T`` defenders (all games of a batch) and ``E`` directed edges.

    Shapes: cand ``(T, F, C)``, cmask ``(T, F)`` bool, cpos ``(T, F, 2)`` (ground position over
    ``R``, world frame), rot ``(T, 2)`` (cos, sin of own azimuth), dxyz ``(T, 3)`` (own position
    over ``r_c``), src/dst ``(E,)`` int64; wide ``(T, WIDE_CHANNELS)`` (:mod:`.wide_view`)
    or None.
    """

    cand: np.ndarray
    cmask: np.ndarray
    cpos: np.ndarray
    rot: np.ndarray
    dxyz: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    wide: np.ndarray | None = None

    def torch(self) -> dict[str, torch.Tensor]:
        import torch

        return {
            k: torch.from_numpy(np.ascontiguousarray(v))
            for k, v in asdict(self).items()
            if v is not None
        }


def edges_from_neighbours(
    neighbours: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Directed edges of the symmetrised graph (both directions of every kept neighbour),
    with global indices ``b * N + i``. Shapes: ``(B, N, F_D)`` -> ``(E,)``, ``(E,)``."""
    b, n, _ = neighbours.shape
    bi, ni, ki = np.nonzero(mask)
    a = bi * n + ni
    c = bi * n + neighbours[bi, ni, ki]
    s = np.concatenate([a, c])
    d = np.concatenate([c, a])
    key = np.unique(s.astype(np.int64) * (b * n) + d)
    return (key // (b * n)).astype(np.int64), (key % (b * n)).astype(np.int64)


def coord_inputs(
    game: Game,
    previous: np.ndarray | None,
    n_candidates: int | None = None,
    lengths: str = "metres",
    breaching: bool = True,
    wide: bool = False,
    candidates: str = "distance",
) -> tuple[CoordInputs, Observation]:
    """Inputs of every defender of ``game`` (``previous``: ``(B, N)`` last targets or None).

    ``n_candidates``: the ``N_A^f`` the network was trained with, when the game perceives
    another number. ``lengths``: one of ``LENGTHS``. ``breaching``: add the breaching-point
    channel (:data:`BREACHING_CHANNELS` in all). ``wide``: add the wide view of everything
    each defender senses (:func:`~perimeter_defense.learn.wide_view.wide_view`). ``candidates``:
    how each defender picks its candidates, one of
    :data:`~perimeter_defense.sim.perception.CANDIDATE_ORDERS`. Returns the
    inputs and the observation (for the candidates' indices)."""
    if lengths not in LENGTHS:
        raise PerimeterDefenseError(f"lengths must be one of {', '.join(LENGTHS)}; got {lengths!r}")
    perception = game.perception_config
    if n_candidates is not None:
        perception = replace(perception, n_intruder_features=n_candidates)
    obs = with_candidates(
        perceive_as(game, perception),
        candidates,
        game.defenders,
        game.intruders,
        game.radius,
        game.defender_alive,
        game.intruder_alive,
        perception,
    )
    r = game.radius
    b, n, f = obs.candidates.shape
    # each defender solves its own candidate pairs on board: payoff p* and breaching azimuth
    # (one solver call for both; the payoffs as local_candidate_payoffs gives them)
    m = obs.candidate_mask
    bb, ii, kk = np.nonzero(m)
    slot_p = np.zeros((b, n, f), dtype=np.float32)
    aim = np.zeros((b, n, f))
    if bb.size:
        aim[bb, ii, kk], p = solve_pairs(
            game.defenders[bb, ii],
            game.intruders[bb, obs.candidates[bb, ii, kk]],
            r,
            game.config.speed_ratio,
            validate=False,
        )
        slot_p[bb, ii, kk] = np.clip(p / r, -PAYOFF_CLIP, PAYOFF_CLIP)
    # the unit of every length the network sees: 1 m, or R for the first networks
    unit = 1.0 if lengths == "metres" else r
    cand_idx = np.maximum(obs.candidates, 0)
    bi = np.arange(b)[:, None, None]
    cpos = game.intruders[bi, cand_idx] / unit  # (B, N, F, 2)
    psi, phi = game.defenders[..., 0], game.defenders[..., 1]
    c, s = np.cos(psi), np.sin(psi)
    ground = (r / unit) * np.cos(phi)[..., None] * np.stack([c, s], -1)
    rel = cpos - ground[:, :, None, :]
    lx = c[..., None] * rel[..., 0] + s[..., None] * rel[..., 1]
    ly = -s[..., None] * rel[..., 0] + c[..., None] * rel[..., 1]
    prev_flag = np.zeros((b, n, f), np.float32)
    if previous is not None and previous.shape == (b, n):
        prev_flag = (obs.candidates == previous[..., None]) & (previous[..., None] >= 0)
    spherical = obs.intruder_features  # [dpsi, phi_D, r / R]
    if lengths == "metres":
        spherical = spherical * r - np.array([0.0, 0.0, r])  # [R dpsi, R phi_D, r - R]
        slot_p = slot_p * r  # p* in seconds, v_D = 1 m/s: a length
        lx, ly = (np.clip(v, -LENGTH_CLIP, LENGTH_CLIP) for v in (lx, ly))
        spherical = np.clip(spherical, -LENGTH_CLIP, LENGTH_CLIP)
        slot_p = np.clip(slot_p, -LENGTH_CLIP, LENGTH_CLIP)
    channels = [
        spherical,
        slot_p[..., None],
        lx[..., None],
        ly[..., None],
        prev_flag[..., None],
        (slot_p < 0)[..., None],
    ]
    if breaching:
        arc = wrap_angle(aim - psi[..., None]) * (r / unit)
        channels.append(np.clip(arc, -LENGTH_CLIP, LENGTH_CLIP)[..., None])
    feats = np.concatenate(channels, -1)
    feats = np.where(m[..., None], feats, 0.0).astype(np.float32)
    cpos = np.where(m[..., None], cpos, 0.0).astype(np.float32)
    rc = max(game.perception_config.communication_range, 1e-12)
    dxyz = dome_to_cartesian(game.defenders, r) / rc
    src, dst = edges_from_neighbours(obs.neighbours, obs.neighbour_mask)
    t = b * n
    return (
        CoordInputs(
            feats.reshape(t, f, candidate_channels(breaching)),
            m.reshape(t, f).copy(),
            cpos.reshape(t, f, 2),
            np.stack([c, s], -1).reshape(t, 2).astype(np.float32),
            dxyz.reshape(t, 3).astype(np.float32),
            src,
            dst,
            wide_view(game, obs).reshape(t, WIDE_CHANNELS) if wide else None,
        ),
        obs,
    )


#: The gap stored for "no such breaching point" (float16 holds no more than 65504).
GAP_NONE = 60_000.0


@dataclass
class StateLabels:
    """The expert's answer for every defender of a state, flat over ``T = B N`` defenders.

    label ``(T,)``: a candidate slot, ``F`` for hold, ``-1`` ignored (:func:`label_states`);
    gap ``(T, F)``: metres from each candidate's breaching point to the expert target's
    (``inf`` where none), the distances soft heading labels are drawn from; arc ``(T,)``:
    signed metres from the defender's azimuth to its target's breaching point (NaN: none).
    """

    label: np.ndarray
    gap: np.ndarray
    arc: np.ndarray


def label_states(
    game: Game,
    obs,
    sees: str = "all",
    incumbent: np.ndarray | None = None,
    keep_bonus: float = 0.0,
    window: float = 2.0,
) -> StateLabels:
    """The expert's answer for every defender of a state: in ``label``, its expert slot,
    ``F`` (hold) when the expert gives it no target, ``-1`` (ignored) when dead or the target
    is not among its candidates; beside it the heading geometry (:class:`StateLabels`).

    ``sees`` (one of ``EXPERT_SEES``):

    - ``"all"``: the full matching (paper eq. 5); a target outside the candidates is ignored;
    - ``"candidates"``: the expert matches each defender only with its own candidates, so
      every label is a choice the defender can make;
    - ``"heading"``: the full matching, and a defender whose target lies outside its candidates
      is labelled with the candidate whose breaching point is nearest the target's: the
      pursuit among its own that moves it the way the expert would, toward its part of the
      perimeter. At large N most expert targets lie outside the ten nearest intruders;
    - ``"window"``: as ``"heading"``, the matching restricted to intruders within ``window``
      metres of each defender's azimuth
      (:func:`~perimeter_defense.policies.expert.window_mask`): targets near the defender,
      which its own view can predict, at almost no cost in pairs at the default density.

    ``incumbent`` ``(B, N)`` and ``keep_bonus`` (seconds): the expert keeps each defender's
    current target unless another matching with as many pairs is better by more than that
    (:func:`~perimeter_defense.policies.expert.expert_assignment`), so the labels of one game
    do not switch between near-equal matchings from one state to the next."""
    p = game.negative_payoffs()
    if sees == "candidates":
        mask = perceived(obs)
    elif sees == "window":
        mask = window_mask(game, window)
    else:
        mask = None
    targets = np.full(p.shape[:2], -1, dtype=np.int64)
    for k in range(game.batch):
        targets[k] = expert_assignment(
            p[k],
            None if mask is None else mask[k],
            None if incumbent is None else incumbent[k],
            keep_bonus,
        )
    label, status = expert_slots(obs, targets, game.defender_alive)
    f = obs.candidates.shape[-1]
    out = np.where(status == LABELLED, label, -1).astype(np.int64)
    out = np.where(status == NO_TARGET, f, out)
    gap, arc = heading_geometry(game, obs, targets)
    if sees in ("heading", "window"):
        lost = (status == NOT_A_CANDIDATE) & obs.candidate_mask.any(-1)
        nearest = np.where(np.isfinite(gap).any(-1), np.argmin(gap, axis=-1), -1)
        out = np.where(lost, nearest, out)
    t = out.size
    return StateLabels(
        out.reshape(-1),
        gap.reshape(t, f).astype(np.float32),
        arc.reshape(t).astype(np.float32),
    )
