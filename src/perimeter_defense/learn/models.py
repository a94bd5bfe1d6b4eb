"""The learned decision networks (rules section 6, paper section 4.4).

``gnn``: per-defender MLP ``(16, 8)`` -> two graph-filter layers ``(32, 128)`` computing
``H(X; S) = sum_{k=0..K} S^k X H_k`` with ReLU -> one linear layer -> masked logits over the
``N_A^f`` candidates. ``mlp``: the same network with ``K = 0``, so each defender decides from its
own inputs alone.

A batch is either padded dense (``x (B, N, D)`` with ``S (B, N, N)``, padded defenders have zero
rows in ``S`` and no candidates) or flat (``x (T, D)`` with a block-diagonal sparse ``S (T, T)``
over all the defenders of many games of different sizes).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from scipy import sparse
from torch import nn

from perimeter_defense.errors import PerimeterDefenseError

MODEL_KINDS = ("gnn", "mlp")
#: Bounds checked before any allocation, so a damaged or crafted configuration cannot ask for
#: hundreds of gigabytes or minutes of graph powers.
MAX_HOPS = 16
MAX_WIDTH = 4096
MAX_INPUT_DIM = 100_000
MAX_CANDIDATES = 1024
#: Most layers of the per-defender MLP and of the graph filters (the paper's have 2 each):
#: every layer is a module, and 100,000 tiny ones take half a minute to build.
MAX_LAYERS = 64
#: Most weights of one network (64 MiB of float32; the shipped gnn-paper holds 20 thousand):
#: within the widths above, 25 layers of 4096 would take 1.7 GB before any check of the weights.
MAX_PARAMETERS = 1 << 24


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a decision network."""

    kind: str = "gnn"
    """gnn (graph filters over the communication graph) or mlp (no communication)."""
    input_dim: int = 62
    """Length of one defender's input vector (see features.input_dim)."""
    n_candidates: int = 10
    """N_A^f: candidate slots, one logit each."""
    mlp_hidden: tuple[int, ...] = (16, 8)
    """Widths of the per-defender MLP."""
    filter_channels: tuple[int, ...] = (32, 128)
    """Output features of each graph-filter layer."""
    hops: int = 3
    """K: highest power of S in each graph filter (ignored, taken as 0, for mlp)."""

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise PerimeterDefenseError(
                f"unknown model {self.kind!r}; choose one of {', '.join(MODEL_KINDS)}"
            )
        if not 0 <= self.hops <= MAX_HOPS:
            raise PerimeterDefenseError(f"hops must lie in [0, {MAX_HOPS}]; got {self.hops!r}")
        for name in ("mlp_hidden", "filter_channels"):
            widths = getattr(self, name)
            if len(widths) > MAX_LAYERS:
                raise PerimeterDefenseError(
                    f"{name} may list at most {MAX_LAYERS} layers; got {len(widths):,}"
                )
            if not all(isinstance(w, int) and 1 <= w <= MAX_WIDTH for w in widths):
                raise PerimeterDefenseError(
                    f"{name} must hold widths in [1, {MAX_WIDTH}]; got {list(widths)[:8]!r}"
                )
        if self.input_dim > MAX_INPUT_DIM or self.n_candidates > MAX_CANDIDATES:
            raise PerimeterDefenseError(
                f"input_dim <= {MAX_INPUT_DIM} and n_candidates <= {MAX_CANDIDATES} required; "
                f"got {self.input_dim}, {self.n_candidates}"
            )
        if self.input_dim < 1 or self.n_candidates < 1:
            raise PerimeterDefenseError(
                f"input_dim and n_candidates must be positive; got {self.input_dim}, "
                f"{self.n_candidates}"
            )
        if self.parameter_count > MAX_PARAMETERS:
            raise PerimeterDefenseError(
                f"the network would hold {self.parameter_count:,} weights, over the limit of"
                f" {MAX_PARAMETERS:,}; narrow mlp_hidden or filter_channels"
            )

    @property
    def parameter_count(self) -> int:
        """Weights of the network this configuration builds (counted, nothing allocated)."""
        total, width = 0, self.input_dim
        for h in self.mlp_hidden:
            total += width * h + h
            width = h
        for c in self.filter_channels:
            total += (self.effective_hops + 1) * width * c + c
            width = c
        return total + width * self.n_candidates + self.n_candidates

    @property
    def effective_hops(self) -> int:
        return self.hops if self.kind == "gnn" else 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mlp_hidden"] = list(self.mlp_hidden)
        d["filter_channels"] = list(self.filter_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        d["mlp_hidden"] = tuple(d.get("mlp_hidden", (16, 8)))
        d["filter_channels"] = tuple(d.get("filter_channels", (32, 128)))
        return cls(**d)


def shift_tensor(shift: np.ndarray | sparse.sparray) -> torch.Tensor:
    """The shift operator as the network reads it: a dense ``(B, N, N)`` array as is, a sparse
    ``(T, T)`` matrix (``Observation.shift_graph``) as a sparse COO tensor, float32."""
    if sparse.issparse(shift):
        coo = sparse.coo_array(shift)
        index = torch.as_tensor(np.stack([coo.row, coo.col]).astype(np.int64))
        values = torch.as_tensor(coo.data, dtype=torch.float32)
        return torch.sparse_coo_tensor(index, values, coo.shape, check_invariants=False).coalesce()
    return torch.from_numpy(np.asarray(shift, dtype=np.float32))


def shift_power_apply(shift: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``S x`` for a dense batched ``S (B, N, N)`` with ``x (B, N, C)``, or sparse ``S (T, T)``
    with ``x (T, C)``."""
    if shift.is_sparse:
        return torch.sparse.mm(shift, x)
    return torch.bmm(shift, x) if shift.dim() == 3 else shift @ x


class GraphFilter(nn.Module):
    """``sum_{k=0..K} S^k X H_k + b`` (paper section 4.3), equal to PyG ``TAGConv(normalize=False)``
    with ``S`` as edge weights.

    Shapes:
        x ``(B, N, C_in)`` with ``S (B, N, N)``, or ``x (T, C_in)`` with sparse ``S (T, T)``
        -> same leading shape with ``C_out``.
    """

    def __init__(self, in_channels: int, out_channels: int, hops: int) -> None:
        super().__init__()
        self.hops = hops
        self.taps = nn.ModuleList(
            nn.Linear(in_channels, out_channels, bias=False) for _ in range(hops + 1)
        )
        self.bias = nn.Parameter(torch.zeros(out_channels))

    def forward(self, x: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        out = self.taps[0](x)
        z = x
        for tap in self.taps[1:]:
            z = shift_power_apply(shift, z)  # S^k X, one more hop of communication
            out = out + tap(z)
        return out + self.bias


class DecisionNetwork(nn.Module):
    """Per-defender MLP, graph filters, linear read-out, masked logits over the candidates.

    Shapes:
        x ``(..., D)``, shift as in :class:`GraphFilter`, candidate_mask ``(..., F_A)`` bool
        -> logits ``(..., F_A)``; empty slots hold the lowest float, so they never win.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        width = config.input_dim
        for h in config.mlp_hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.encoder = nn.Sequential(*layers)
        self.filters = nn.ModuleList()
        for c in config.filter_channels:
            self.filters.append(GraphFilter(width, c, config.effective_hops))
            width = c
        self.readout = nn.Linear(width, config.n_candidates)

    def forward(
        self, x: torch.Tensor, shift: torch.Tensor, candidate_mask: torch.Tensor
    ) -> torch.Tensor:
        if shift.is_sparse and x.dim() == 3:
            # padded games with a sparse block-diagonal S over all their defenders: O(N k)
            lead = x.shape[:2]
            flat = self.forward(
                x.reshape(-1, x.shape[-1]),
                shift,
                candidate_mask.reshape(-1, candidate_mask.shape[-1]),
            )
            return flat.reshape(*lead, -1)
        z = self.encoder(x)
        for f in self.filters:
            z = torch.relu(f(z, shift))
        logits = self.readout(z)
        return logits.masked_fill(~candidate_mask, torch.finfo(logits.dtype).min)


def build_model(config: ModelConfig) -> DecisionNetwork:
    """A freshly initialised network (draws from torch's generator: seed it first)."""
    return DecisionNetwork(config)


def block_diagonal_shift(shifts: list[np.ndarray]) -> torch.Tensor:
    """Sparse block-diagonal ``S`` of several games of different sizes.

    Shapes:
        shifts: list of ``(N_g, N_g)`` -> sparse COO ``(sum N_g, sum N_g)`` float32.
    """
    rows, cols, vals = [], [], []
    offset = 0
    for s in shifts:
        r, c = np.nonzero(s)
        rows.append(r + offset)
        cols.append(c + offset)
        vals.append(s[r, c])
        offset += s.shape[0]
    index = torch.as_tensor(
        np.stack(
            [np.concatenate(rows or [np.zeros(0, int)]), np.concatenate(cols or [np.zeros(0, int)])]
        ),
        dtype=torch.long,
    )
    values = torch.as_tensor(np.concatenate(vals or [np.zeros(0)]), dtype=torch.float32)
    return torch.sparse_coo_tensor(
        index, values, (offset, offset), check_invariants=True
    ).coalesce()


@dataclass
class PaddedBatch:
    """Games of different sizes padded to the largest ``N``.

    Shapes:
        x ``(B, N_max, D)``, shift ``(B, N_max, N_max)``, candidate_mask ``(B, N_max, F_A)``,
        valid ``(B, N_max)`` bool (a real defender, not padding).
    """

    x: torch.Tensor
    shift: torch.Tensor
    candidate_mask: torch.Tensor
    valid: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.bool))


def pad_games(
    xs: list[np.ndarray], shifts: list[np.ndarray], masks: list[np.ndarray]
) -> PaddedBatch:
    """Stack games ``x (N_g, D)``, ``S (N_g, N_g)``, ``mask (N_g, F_A)`` into one padded batch."""
    b = len(xs)
    n = max((x.shape[0] for x in xs), default=0)
    d = xs[0].shape[-1] if xs else 0
    f = masks[0].shape[-1] if masks else 0
    x = np.zeros((b, n, d), np.float32)
    s = np.zeros((b, n, n), np.float32)
    m = np.zeros((b, n, f), bool)
    v = np.zeros((b, n), bool)
    for g in range(b):
        k = xs[g].shape[0]
        x[g, :k], s[g, :k, :k], m[g, :k], v[g, :k] = xs[g], shifts[g], masks[g], True
    return PaddedBatch(
        torch.from_numpy(x), torch.from_numpy(s), torch.from_numpy(m), torch.from_numpy(v)
    )
