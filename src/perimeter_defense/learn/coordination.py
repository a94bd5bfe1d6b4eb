"""A learned coordination policy: decentralised assignment with no hand-written negotiation.

Each defender describes each of its ``N_A^f`` candidate intruders in its own frame (relative
azimuth, elevation, distance, payoff ``p*``, the intruder's ground position relative to the
defender rotated into its frame, and whether it was the defender's previous target). Lengths are
in metres (``lengths="metres"``, arc lengths ``R dpsi`` and ``R phi_D``, the intruder's distance
``r - R`` to the perimeter): the scenario keeps the density of agents constant as ``N`` grows
(``R = sqrt(N / 10)``), so a local situation looks the same at every team size in metres, while
in units of ``R`` (``lengths="radius"``, the first networks' inputs) the same neighbourhood
shrinks tenfold from N = 10 to N = 1000. A few
rounds of learned message passing then run over the communication graph (each round is one
hop, so ``rounds <= K`` keeps the decision inside the ``K``-hop neighbourhood):

- every defender sends, per candidate, a fixed-size message (a learned embedding of its hidden
  state, its current log-probability of choosing that candidate and its payoff) together with
  the candidate's ground position;
- the receiver matches each of its own candidates against the sender's candidates by ground
  position (a Gaussian kernel of the position difference: about 1 for the same intruder, 0
  otherwise), so it reads "that neighbour wants my candidate ``a`` this much, from this
  payoff", plus the sender's offset;
- each candidate's hidden state is updated from those matched messages (summed over
  neighbours with ``index_add_``), and new logits are read out.

The last round's logits, plus a ``hold`` logit, give the decision: ``argmax``, no extra rules
(the policies ``gnn`` and ``mlp`` that take it are in :mod:`.coordination_policy`).
All tensors are per defender or per edge (edges of the symmetrised communication graph, at most
``N_D^f`` kept neighbours per defender), so cost grows linearly with the team size.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.checkpoint import check_state_tensors, read_checkpoint_file
from perimeter_defense.learn.coordination_inputs import (
    CAND_CHANNELS,
    LENGTHS,
    CoordInputs,
    candidate_channels,
    coord_inputs,
    edges_from_neighbours,
    label_states,
)
from perimeter_defense.learn.coordination_kernels import edge_pool, match_triples
from perimeter_defense.learn.models import MAX_CANDIDATES, MAX_HOPS, MAX_WIDTH
from perimeter_defense.learn.wide_view import WIDE_CHANNELS
from perimeter_defense.sim.perception import CANDIDATE_ORDERS

CHECKPOINT_FORMAT = "perimeter-defense/coordination-v1"
__all__ = [
    "CAND_CHANNELS",
    "CoordConfig",
    "CoordInputs",
    "CoordinationNetwork",
    "coord_inputs",
    "edges_from_neighbours",
    "label_states",
    "load_coord",
    "save_coord",
]


# --------------------------------------------------------------------------- model
@dataclass(frozen=True)
class CoordConfig:
    n_candidates: int = 10
    hidden: int = 48
    message: int = 32
    rounds: int = 3
    sigma: float = 0.02
    """Width of the position-matching kernel, in the units of ``lengths``."""
    use_messages: bool = True
    """False: no communication at all (the ``mlp`` policy)."""
    lengths: str = "metres"
    """Units of the input lengths: ``metres`` or ``radius`` (over R, release 0.2.0's)."""
    breaching_feature: bool = True
    """Describe each candidate also by its pair's breaching point (release 0.2.0's: no)."""
    wide: bool = False
    """Read the wide view of everything the defender senses (:mod:`.wide_view`)."""
    defender_rounds: int = 0
    """Rounds of defender-to-defender messages on every edge before the candidate rounds
    (each one hop; 0: messages only between matched candidate slots, release 0.3.0's)."""
    aim_head: bool = False
    """A regression head for the arc to the expert target's breaching point (training only)."""
    candidates: str = "distance"
    """How each defender picks its candidates among the intruders it senses: the nearest
    (paper section 3.2, release 0.3.0's) or the nearest in azimuth (``CANDIDATE_ORDERS``)."""

    def __post_init__(self) -> None:
        for name, value, top in (
            ("n_candidates", self.n_candidates, MAX_CANDIDATES),
            ("hidden", self.hidden, MAX_WIDTH),
            ("message", self.message, MAX_WIDTH),
            ("rounds", self.rounds, MAX_HOPS),
            ("defender_rounds", self.defender_rounds, MAX_HOPS),
        ):
            low = 0 if name in ("rounds", "defender_rounds") else 1
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= top:
                raise PerimeterDefenseError(
                    f"{name} must lie within bounds (<= {top}); got {value!r}"
                )
        if not 0 < self.sigma < 10:
            raise PerimeterDefenseError(f"sigma must lie in (0, 10); got {self.sigma!r}")
        if self.candidates not in CANDIDATE_ORDERS:
            raise PerimeterDefenseError(
                f"candidates must be one of {', '.join(CANDIDATE_ORDERS)}; got {self.candidates!r}"
            )
        if self.lengths not in LENGTHS:
            raise PerimeterDefenseError(
                f"lengths must be one of {', '.join(LENGTHS)}; got {self.lengths!r}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, o))


class CoordinationNetwork(nn.Module):
    """Per-candidate encoder, optionally a defender state (the wide view and
    ``defender_rounds`` of messages between neighbouring defenders) read into every candidate,
    ``rounds`` of position-matched message passing, read-out of ``F + 1`` logits (the
    candidates, then hold)."""

    def __init__(self, config: CoordConfig) -> None:
        super().__init__()
        self.config = config
        h, d = config.hidden, config.message
        self.encoder = _mlp(candidate_channels(config.breaching_feature) + 1, h, h)
        self.pool = _mlp(2 * h, h, h)
        self.send = nn.ModuleList(_mlp(h + 3, h, d) for _ in range(config.rounds))
        self.edge = nn.ModuleList(_mlp(d + 1 + 4, h, d) for _ in range(config.rounds))
        self.update = nn.ModuleList(_mlp(2 * h + d + 1, h, h) for _ in range(config.rounds))
        self.readout = nn.Linear(h, 1)
        self.hold = _mlp(h, h, 1)
        if config.wide:
            self.wide_encoder = _mlp(WIDE_CHANNELS, h, h)
        k = config.defender_rounds
        # defender messages: the sender's state and where it sits in the receiver's frame
        self.defender_send = nn.ModuleList(_mlp(h + 4, h, d) for _ in range(k))
        self.defender_update = nn.ModuleList(_mlp(h + d + 1, h, h) for _ in range(k))
        if self.has_state:
            self.joint = _mlp(2 * h, h, h)
        if config.aim_head:
            self.aim = _mlp(h, h, 1)

    @property
    def has_state(self) -> bool:
        """Whether the network keeps a defender state beside its candidates."""
        return self.config.wide or self.config.defender_rounds > 0

    def _context(
        self, z: torch.Tensor, mask: torch.Tensor, state: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Defender-level summary of its candidates (masked max and mean), plus the defender
        state where there is one, ``(T, h)``."""
        mf = mask.unsqueeze(-1).to(z.dtype)
        return self._summary(z * mf, *_summary_masks(mask, mf), state)

    def _summary(
        self,
        z: torch.Tensor,
        hidden: torch.Tensor,
        has_any: torch.Tensor,
        count: torch.Tensor,
        state: torch.Tensor | None,
    ) -> torch.Tensor:
        """:meth:`_context` of candidates ``z`` already zero outside the mask, the masks of
        :func:`_summary_masks` given (so that a caller can make them once)."""
        zmax = torch.where(has_any, z.masked_fill(hidden, -1e4).amax(1), 0.0)
        out = self.pool(torch.cat([zmax, z.sum(1) / count], -1))
        return out if state is None else out + state

    def _defender_state(
        self,
        z: torch.Tensor,
        cmask: torch.Tensor,
        wide: torch.Tensor | None,
        geo: torch.Tensor,
        src: torch.Tensor,
        dst: torch.Tensor,
        fused: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor] | tuple[None, torch.Tensor]:
        """The defender state ``(T, h)`` and the candidates ``z`` that have read it.

        The state starts from the defender's candidates and its wide view, then takes
        ``defender_rounds`` of messages from every neighbour (summed; one hop each), so what
        a defender senses and where its neighbours stand spread beyond the shared slots.
        """
        if not self.has_state:
            return None, z
        cfg = self.config
        mf = cmask.unsqueeze(-1).to(z.dtype)
        state = self._context(z, cmask)
        if cfg.wide:
            if wide is None:
                raise PerimeterDefenseError("this network reads the wide view; none was given")
            state = state + self.wide_encoder(wide)
        t = state.shape[0]
        degree = torch.zeros(t, 1, dtype=z.dtype).index_add_(
            0, dst, torch.ones(dst.shape[0], 1, dtype=z.dtype)
        )
        for r in range(cfg.defender_rounds):
            msg = self.defender_send[r](torch.cat([state[src], geo], -1))
            inbox = torch.zeros(t, msg.shape[-1], dtype=msg.dtype).index_add_(0, dst, msg)
            state = state + self.defender_update[r](torch.cat([state, inbox, degree], -1))
        h = z.shape[-1]
        if fused:  # the joint's first layer on [z, state]: the state's term once per defender
            first, second = _linears(self.joint)
            w = first.weight
            pre = z @ w[:, :h].T + (state @ w[:, h:].T + first.bias).unsqueeze(1)
            return state, z + second(torch.relu(pre)) * mf
        z = z + self.joint(torch.cat([z, state.unsqueeze(1).expand(-1, z.shape[1], h)], -1)) * mf
        return state, z

    def _logits(self, z: torch.Tensor, ctx: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        cand = self.readout(z).squeeze(-1).masked_fill(~mask, -1e4)
        return torch.cat([cand, self.hold(ctx)], -1)

    @staticmethod
    def _edge_geometry(rot, dxyz, src, dst) -> torch.Tensor:
        """Per-edge geometry ``(E, 4)``, in the receiver's frame: the sender's offset over
        ``r_c`` (x, y, z, its norm)."""
        off = dxyz[src] - dxyz[dst]
        c, s = rot[dst, 0], rot[dst, 1]
        ox = c * off[:, 0] + s * off[:, 1]
        oy = -s * off[:, 0] + c * off[:, 1]
        return torch.stack([ox, oy, off[:, 2], off.norm(dim=-1)], -1)

    def _matches(self, cmask, cpos, geo, src, dst):
        """The matched triples ``(edge, a, b)``, ``(P,)`` each, with their kernel weights
        ``(P, 1)``."""
        sigma = self.config.sigma
        # position match of every receiver candidate a with every sender candidate b: only the
        # triples (edge, a, b) where both hold (about) the same intruder carry a message
        diff2 = (cpos[dst].unsqueeze(2) - cpos[src].unsqueeze(1)).pow(2).sum(-1)  # (E, F, F)
        near = (diff2 < (6 * sigma) ** 2) & cmask[dst].unsqueeze(2) & cmask[src].unsqueeze(1)
        pe, pa, pb = torch.nonzero(near, as_tuple=True)
        ph = torch.exp(-diff2[pe, pa, pb] / (2 * sigma**2)).unsqueeze(-1)
        return pe, pa, pb, ph

    def aim_of(self, ctx: torch.Tensor) -> torch.Tensor:
        """``(T,)`` the predicted arc to the expert target's breaching point (metres)."""
        return self.aim(ctx).squeeze(-1)

    def forward(
        self,
        cand: torch.Tensor,
        cmask: torch.Tensor,
        cpos: torch.Tensor,
        rot: torch.Tensor,
        dxyz: torch.Tensor,
        src: torch.Tensor,
        dst: torch.Tensor,
        wide: torch.Tensor | None = None,
        all_rounds: bool = False,
        with_aim: bool = False,
    ):
        """The logits ``(T, F + 1)`` (``all_rounds``: a list, one per round, the last one's
        last); ``with_aim``: a pair, with :meth:`aim_of` of the last context."""
        out, ctx = self._forward(cand, cmask, cpos, rot, dxyz, src, dst, wide, all_rounds)
        return (out, self.aim_of(ctx)) if with_aim else out

    def _forward(self, cand, cmask, cpos, rot, dxyz, src, dst, wide, all_rounds):
        cfg = self.config
        mf = cmask.unsqueeze(-1).to(cand.dtype)
        z = self.encoder(torch.cat([cand, mf], -1)) * mf
        geo = self._edge_geometry(rot, dxyz, src, dst)
        state, z = self._defender_state(z, cmask, wide, geo, src, dst)
        ctx = self._context(z, cmask, state)
        logits = self._logits(z, ctx, cmask)
        outs = [logits]
        if not cfg.use_messages:
            return (outs if all_rounds else logits), ctx
        t, f = cmask.shape
        pe, pa, pb, ph = self._matches(cmask, cpos, geo, src, dst)
        pgeo = geo[pe]
        slot = dst[pe] * f + pa  # receiver candidate, flat
        srow = src[pe] * f + pb  # sender candidate, flat
        count = torch.zeros(t * f, 1, dtype=cand.dtype).index_add_(0, slot, ph).view(t, f, 1)
        for r in range(cfg.rounds):
            logp = torch.log_softmax(logits, -1)[:, :f]  # (T, F)
            payload = torch.cat(
                [
                    z,
                    logp.clamp_min(-20).unsqueeze(-1),
                    cand[..., 3:4],
                    logits[:, f:].expand(-1, f).unsqueeze(-1),
                ],
                -1,
            )
            sent = (self.send[r](payload) * mf).reshape(t * f, -1)  # (T F, d)
            matched = sent[srow] * ph  # (P, d)
            msg = self.edge[r](torch.cat([matched, ph, pgeo], -1)) * ph.clamp_max(1.0)
            inbox = torch.zeros(t * f, msg.shape[-1], dtype=msg.dtype)
            inbox.index_add_(0, slot, msg)
            inbox = inbox.view(t, f, -1)
            z = (
                z
                + self.update[r](
                    torch.cat([z, ctx.unsqueeze(1).expand(-1, f, -1), inbox, count], -1)
                )
                * mf
            )
            ctx = self._context(z, cmask, state)
            logits = self._logits(z, ctx, cmask)
            outs.append(logits)
        return (outs if all_rounds else logits), ctx

    @torch.inference_mode()
    def decide(
        self,
        cand: torch.Tensor,
        cmask: torch.Tensor,
        cpos: torch.Tensor,
        rot: torch.Tensor,
        dxyz: torch.Tensor,
        src: torch.Tensor,
        dst: torch.Tensor,
        wide: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The last round's logits of :meth:`forward`, computed for inference only.

        The same function, regrouped so that no layer runs on the ``P`` matched (edge,
        candidate, candidate) triples (about 5 per candidate): every layer in front of
        the edge network's ReLU is linear, so its terms are computed once per candidate
        row (``T F``) or edge (``E``) and gathered; behind the ReLU, the second linear
        layer and the sum over the inbox commute, so the sum runs over ``h`` channels and
        the layer once per candidate row. Defender-level terms (the context, the hold
        logit) enter as ``(T, h)`` rows instead of being broadcast over ``F`` first.
        Equal to ``forward`` up to float rounding (a test checks logits and argmax).
        """
        cfg = self.config
        t, f = cmask.shape
        mf = cmask.unsqueeze(-1).to(cand.dtype)
        z = self.encoder(torch.cat([cand, mf], -1)) * mf
        geo = self._edge_geometry(rot, dxyz, src, dst)
        state, z = self._defender_state(z, cmask, wide, geo, src, dst, fused=True)
        # _context with its masks made once: z is zero outside the mask here
        masks = _summary_masks(cmask, mf)
        ctx = self._summary(z, *masks, state)
        logits = self._logits(z, ctx, cmask)
        if not cfg.use_messages or cfg.rounds == 0:
            return logits
        # the matched triples of _matches, found by one compiled pass over the edges
        pe_np, slot_np, srow_np, ph_np = match_triples(
            np.ascontiguousarray(cpos.numpy()),
            np.ascontiguousarray(cmask.numpy()),
            np.ascontiguousarray(src.numpy()),
            np.ascontiguousarray(dst.numpy()),
            float(self.config.sigma),
        )
        slot = torch.from_numpy(slot_np)
        ph = torch.from_numpy(ph_np).unsqueeze(-1)
        count = torch.zeros(t * f, 1, dtype=cand.dtype).index_add_(0, slot, ph)
        d = cfg.message
        h = z.shape[-1]
        for r, weights in enumerate(self._round_weights()):
            send_rows, send_hold, send_bias, edge_a, edge_ph, edge_geo, edge_bias = weights[:7]
            update_z, update_ctx, folded, folded_count, update_bias = weights[7:]
            logp = torch.log_softmax(logits, -1)[:, :f].clamp_min(-20)
            # send0 on [z, logp, payoff, hold]: one product on the candidate rows, and the
            # hold logit as one number per defender
            rows = torch.cat([z, logp.unsqueeze(-1), cand[..., 3:4]], -1).reshape(t * f, h + 2)
            hid = torch.addmm(send_bias, rows, send_rows).view(t, f, -1)
            hid += (logits[:, f:] * send_hold).unsqueeze(1)
            sent = _linears(self.send[r])[1](hid.relu_())
            sent *= mf  # (T, F, d)
            # edge0 on [sent[srow] * ph, ph, geo]: linear, so gather its per-row terms
            a = sent.reshape(t * f, d) @ edge_a  # (T F, h)
            g = torch.addmm(edge_bias, geo, edge_geo)  # (E, h)
            # sum_P ph * edge2(hidden) = edge2.weight @ (sum_P ph * hidden) + bias * count
            pooled = torch.zeros(t * f, a.shape[-1], dtype=a.dtype)
            edge_pool(
                a.numpy(),
                edge_ph.numpy(),
                g.numpy(),
                ph_np,
                srow_np,
                pe_np,
                slot_np,
                pooled.numpy(),
            )
            # update0 on [z, ctx, inbox, count], the inbox being edge2 of the pooled sum: the
            # two layers are one product (weights folded), ctx one row per defender
            pre = torch.addmm(update_bias, z.reshape(t * f, h), update_z)
            pre.addmm_(pooled, folded)
            pre += count * folded_count
            pre = pre.view(t, f, -1)
            pre += (ctx @ update_ctx).unsqueeze(1)
            step = _linears(self.update[r])[1](pre.relu_())
            step *= mf
            z = z + step
            ctx = self._summary(z, *masks, state)
            logits = self._logits(z, ctx, cmask)
        return logits

    def _round_weights(self) -> list[tuple[torch.Tensor, ...]]:
        """Per message round, the pieces of its layers that :meth:`decide` multiplies by, as
        contiguous (transposed) tensors, the edge and update layers folded where they are
        linear in a row; kept until a parameter changes (its version counter moves)."""
        slots = self.__dict__.get("_parameter_slots")
        if slots is None:  # walking the modules costs about 1 ms a call: once
            slots = [(m._parameters, n) for m in self.modules() for n in m._parameters]
            object.__setattr__(self, "_parameter_slots", slots)
        # a parameter replaced by a new tensor or changed in place (a version bump) shows here
        key = tuple((id(t), t._version) for t in (table[n] for table, n in slots))
        cached = getattr(self, "_round_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        h, d = self.config.hidden, self.config.message
        out = []
        with torch.no_grad():
            for r in range(self.config.rounds):
                send0, _ = _linears(self.send[r])
                edge0, edge2 = _linears(self.edge[r])
                update0, _ = _linears(self.update[r])
                w, w1, wu = send0.weight, edge0.weight, update0.weight
                w_in = wu[:, 2 * h : 2 * h + d]
                pieces = (
                    w[:, : h + 2].T,  # on [z, logp, payoff]
                    w[:, -1],  # on the hold logit
                    send0.bias,
                    w1[:, :d].T,  # on the matched message
                    w1[:, d],  # on the kernel weight
                    w1[:, d + 1 :].T,  # on the edge geometry
                    edge0.bias,
                    wu[:, :h].T,  # on z
                    wu[:, h : 2 * h].T,  # on the context
                    (w_in @ edge2.weight).T,  # on the pooled hidden units
                    w_in @ edge2.bias + wu[:, -1],  # on the count
                    update0.bias,
                )
                out.append(tuple(x.detach().clone().contiguous() for x in pieces))
        object.__setattr__(self, "_round_cache", (key, out))
        return out


def _summary_masks(
    mask: torch.Tensor, mf: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What the masked max and mean of the candidates need: the slots left out ``(T, F, 1)``,
    whether a defender has any ``(T, 1)`` and how many it has, at least one ``(T, 1)``."""
    return ~mask.unsqueeze(-1), mask.any(1, keepdim=True), mf.sum(1).clamp_min(1.0)


def _linears(block: nn.Module) -> tuple[nn.Linear, nn.Linear]:
    """The two linear layers of an :func:`_mlp` block."""
    first, _, second = list(block.children())
    assert isinstance(first, nn.Linear) and isinstance(second, nn.Linear)
    return first, second


def save_coord(model: CoordinationNetwork, path: str | os.PathLike, **meta) -> None:
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "config": model.config.to_dict(),
            "state_dict": model.state_dict(),
            "meta": meta,
        },
        path,
    )


def load_coord(path: str | os.PathLike) -> tuple[CoordinationNetwork, dict]:
    """A coordination network and its metadata, checked before use (bounded sizes, finite
    weights, a configuration that fits them)."""
    path = Path(path)
    data = read_checkpoint_file(path, CHECKPOINT_FORMAT)
    try:
        # networks saved before these fields saw lengths over R and no breaching channel
        config = CoordConfig(**{"lengths": "radius", "breaching_feature": False, **data["config"]})
        # names, shapes and finiteness checked against a network built on the meta device,
        # so a configuration its weights do not fill is refused before anything is allocated
        state = check_state_tensors(
            data["state_dict"], "state_dict", lambda: CoordinationNetwork(config)
        )
        model = CoordinationNetwork(config)
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        reason = " ".join(str(exc).split())[:300]
        raise PerimeterDefenseError(
            f"checkpoint {str(path)!r} does not match its configuration: {reason}"
        ) from None
    model.eval()
    return model, data.get("meta", {})


# --------------------------------------------------------------------------- policy
