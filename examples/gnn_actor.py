"""A graph-neural-network actor on the environments' communication graph.

Each defender scores its candidate slots from their own features and from a context vector
that rounds of message passing build over the communication graph: the graph comes from the
environment as padded neighbour indices and a mask per defender (``("defender",
"neighbours")`` and ``("defender", "neighbour_mask")`` in the TorchRL env, ``neighbours`` in
the batched env's observation, ``infos[agent]["neighbours"]`` in the PettingZoo env). The
candidate scorer is shared across slots, so the actor is equivariant to the slot order; the
hold logit comes from the context alone. With ``rounds=0`` it is the same actor without
communication.

Shapes: ``observation (..., N, D)`` (the flat layout), ``neighbours (..., N, K)`` int64
(``-1`` padded), ``neighbour_mask (..., N, K)`` bool -> ``logits (..., N, N_A^f + 1)``.
"""

from __future__ import annotations

import torch
from torch import nn


def gather_neighbours(h: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
    """``h (..., N, W)`` at each defender's neighbours: ``(..., N, K, W)`` (padding: row 0)."""
    lead = h.shape[:-2]
    n, w = h.shape[-2:]
    k = neighbours.shape[-1]
    flat_h = h.reshape(-1, n, w)
    index = neighbours.clamp(min=0).reshape(flat_h.shape[0], n * k)
    picked = torch.gather(flat_h, 1, index.unsqueeze(-1).expand(-1, -1, w))
    return picked.reshape(*lead, n, k, w)


class GraphActor(nn.Module):
    """Candidate-slot logits from own perception plus ``rounds`` of neighbour messages."""

    def __init__(self, layout: dict[str, slice], width: int = 64, rounds: int = 2) -> None:
        super().__init__()
        self.layout = layout
        self.n_slots = (layout["intruders"].stop - layout["intruders"].start) // 3
        self.n_neighbours = layout["defender_mask"].stop - layout["defender_mask"].start
        self.rounds = rounds
        self.target = "target_mask" in layout  # the env's observe_target option
        self.payoff = "payoffs" in layout  # the env's observe_payoff option
        self.slot = nn.Sequential(
            nn.Linear(4 + self.target + 3 * self.payoff, width),
            nn.Tanh(),
            nn.Linear(width, width),
            nn.Tanh(),
        )
        self.own = nn.Sequential(nn.Linear(2 * width, width), nn.Tanh())
        self.edge = nn.Sequential(nn.Linear(3 + width, width), nn.Tanh())
        self.update = nn.ModuleList(
            nn.Sequential(nn.Linear(2 * width, width), nn.Tanh()) for _ in range(rounds)
        )
        self.score = nn.Sequential(nn.Linear(2 * width, width), nn.Tanh(), nn.Linear(width, 1))
        self.hold = nn.Linear(width, 1)

    def forward(
        self,
        observation: torch.Tensor,
        neighbours: torch.Tensor,
        neighbour_mask: torch.Tensor,
    ) -> torch.Tensor:
        lay = self.layout
        slots = observation[..., lay["intruders"]].unflatten(-1, (self.n_slots, 3))
        slot_mask = observation[..., lay["intruder_mask"]] > 0.5
        offsets = observation[..., lay["defenders"]].unflatten(-1, (self.n_neighbours, 3))
        # the relative azimuth enters as (cos, sin): no jump at +-pi
        parts = [torch.cos(slots[..., :1]), torch.sin(slots[..., :1]), slots[..., 1:]]
        if self.target:  # "I chased this one in the last step": lets the actor commit
            parts.append(observation[..., lay["target_mask"]].unsqueeze(-1))
        if self.payoff:  # the pair's payoff (negative: catchable) and where it meets
            pay = observation[..., lay["payoffs"]].unflatten(-1, (self.n_slots, 2))
            parts += [pay[..., :1], torch.cos(pay[..., 1:]), torch.sin(pay[..., 1:])]
        x = torch.cat(parts, dim=-1)
        e = self.slot(x) * slot_mask.unsqueeze(-1)  # (..., N, F, W)
        count = slot_mask.sum(-1, keepdim=True).clamp(min=1)
        pooled = torch.cat([e.sum(-2) / count, e.max(-2).values], dim=-1)
        h = self.own(pooled)  # (..., N, W)
        mask = neighbour_mask.unsqueeze(-1).to(h.dtype)
        degree = mask.sum(-2).clamp(min=1)
        for update in self.update:
            near = gather_neighbours(h, neighbours)  # (..., N, K, W)
            message = self.edge(torch.cat([offsets, near], dim=-1)) * mask
            h = h + update(torch.cat([h, message.sum(-2) / degree], dim=-1))
        context = h.unsqueeze(-2).expand_as(e)
        scores = self.score(torch.cat([e, context], dim=-1)).squeeze(-1)  # (..., N, F)
        return torch.cat([scores, self.hold(h)], dim=-1)
