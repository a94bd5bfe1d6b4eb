"""What each defender senses and whom it talks to (paper section 4.1, Table 3; rules section 5).

All arrays are batch-first over ``B`` games of ``N`` defenders and ``M`` intruders; dead agents
are masked out. Padded slots hold index ``-1`` and zero features.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.sim import spatial
from perimeter_defense.sim.geometry import dome_to_cartesian, wrap_angle

#: Most intruders (N_A^f) and defenders (N_D^f) one defender keeps: every observation holds
#: ``(B, N, N_A^f)`` arrays, so a count of 10**9 would end in a MemoryError, not an answer.
MAX_FEATURES = 1024


@dataclass(frozen=True)
class PerceptionConfig:
    """Sensing and communication parameters (paper Table 3)."""

    field_of_view: float = np.pi
    """Horizontal field of view, facing outward from the dome (radians)."""
    sensing_range: float = np.inf
    """Ground distance beyond which a defender senses nothing (metres)."""
    n_intruder_features: int = 10
    """N_A^f: nearest sensed intruders kept as candidates."""
    n_defender_features: int = 3
    """N_D^f: nearest defenders within range kept as communication neighbours."""
    communication_range: float = 1.0
    """r_c: 3-D distance within which two defenders can talk (metres)."""
    hops: int = 3
    """K: hops of the communication graph whose sensed intruders greedy and random consider."""

    def __post_init__(self) -> None:
        if not 0 < self.field_of_view <= 2 * np.pi:
            raise PerimeterDefenseError(
                f"field_of_view must lie in (0, 2 pi]; got {self.field_of_view!r}"
            )
        if not self.sensing_range > 0:
            raise PerimeterDefenseError(
                f"sensing_range must be positive; got {self.sensing_range!r}"
            )
        for name in ("n_intruder_features", "n_defender_features", "hops"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise PerimeterDefenseError(f"{name} must be an integer; got {value!r}")
        if self.n_intruder_features < 1 or self.n_defender_features < 0:
            raise PerimeterDefenseError(
                f"feature counts must be >= 1 and >= 0; got {self.n_intruder_features}, "
                f"{self.n_defender_features}"
            )
        if max(self.n_intruder_features, self.n_defender_features) > MAX_FEATURES:
            raise PerimeterDefenseError(
                f"feature counts must be at most {MAX_FEATURES:,} (each is a slot of every"
                f" defender's observation in every game); got {self.n_intruder_features:,},"
                f" {self.n_defender_features:,}"
            )
        if not self.communication_range >= 0:
            raise PerimeterDefenseError(
                f"communication_range must be non-negative; got {self.communication_range!r}"
            )
        if self.hops < 0:
            raise PerimeterDefenseError(f"hops must be non-negative; got {self.hops!r}")


#: Team size above which the communication graph reaches the policies as a sparse matrix
#: (``Observation.links``, the learned policies' shift); at or below it, dense ``(B, N, N)``.
SPARSE_GRAPH_ABOVE = 128

#: Pairs ``N M`` per game above which the game's threat searches take the sparse path of
#: :mod:`~perimeter_defense.sim.spatial` (the same answer as the dense path, cheaper there).
SPARSE_PAIRS_ABOVE = 24 * 24
#: Pairs per game above which :func:`observe` and the K-hop reach go sparse (their fixed
#: overhead, sparse matrices and trees, pays from about 64 against 64; measured).
SPARSE_PERCEPTION_ABOVE = 64 * 64

_FORCED: list[str | None] = [None]


def sparse_path(pairs: int, above: int | None = None) -> bool:
    """Whether a game of ``pairs`` defender-intruder pairs takes the sparse path: above
    ``above`` (default ``SPARSE_PAIRS_ABOVE``), unless :func:`forced_path` says otherwise."""
    if _FORCED[0] is not None:
        return _FORCED[0] == "sparse"
    return pairs > (SPARSE_PAIRS_ABOVE if above is None else above)


@contextmanager
def forced_path(method: str | None) -> Iterator[None]:
    """Within the block every size takes ``method`` (``"dense"``: the reference, as before
    the sparse path existed; ``"sparse"``; ``None``: by size). For tests and benchmarks."""
    if method not in (None, "dense", "sparse"):
        raise PerimeterDefenseError(f"method must be dense, sparse or None; got {method!r}")
    before = _FORCED[0]
    _FORCED[0] = method
    try:
        yield
    finally:
        _FORCED[0] = before


@dataclass
class Observation:
    """Perception of every defender of a batch of games.

    Shapes:
        sensed: ``(B, N, M)`` bool, intruder in the field of view and range of the defender.
        candidates: ``(B, N, F_A)`` intruder index of each candidate slot, clockwise, ``-1`` padded.
        candidate_mask: ``(B, N, F_A)`` bool, slot holds an intruder.
        intruder_features: ``(B, N, F_A, 3)`` ``[wrap(psi_A - psi_D), phi_D, r / R]`` per slot.
        neighbours: ``(B, N, F_D)`` defender index of each neighbour slot, nearest first.
        neighbour_mask: ``(B, N, F_D)`` bool.
        defender_features: ``(B, N, F_D, 3)`` neighbour position minus own, 3-D, over ``r_c``.
        adjacency: ``(B, N, N)`` symmetrised 0/1 adjacency of the communication graph.
        shift: ``(B, N, N)`` graph shift operator ``D^-1/2 A D^-1/2``.
        graph, shift_graph: the same two as sparse block-diagonal ``(B N, B N)`` CSR matrices
            (row ``g N + i``: defender ``i`` of game ``g``).

    The ``(B, N, M)`` and ``(B, N, N)`` arrays are built on first access only, so a large team
    that never asks for them costs ``O(N k)``.
    """

    candidates: np.ndarray
    candidate_mask: np.ndarray
    intruder_features: np.ndarray
    neighbours: np.ndarray
    neighbour_mask: np.ndarray
    defender_features: np.ndarray
    _store: dict = field(default_factory=dict, repr=False)

    @property
    def team_size(self) -> int:
        return int(self.candidates.shape[1])

    def _built(self, key: str):
        """What :func:`observe` kept to build the lazy arrays; an observation made of the six
        per-defender arrays alone (the environments' kernel) has none of it."""
        if key not in self._store:
            raise PerimeterDefenseError(
                "this observation holds the per-defender arrays only (candidates and"
                " neighbours); sensed sets and graphs come from sim.perception.observe"
            )
        return self._store[key]

    @property
    def sensed(self) -> np.ndarray:
        if "sensed" not in self._store:
            self._store["sensed"] = sensed_intruders(*self._built("sensing_inputs"))[0]
        return self._store["sensed"]

    @property
    def adjacency(self) -> np.ndarray:
        if "adjacency" not in self._store:
            self._store["adjacency"] = _block_dense(self.graph, *self.candidates.shape[:2])
        return self._store["adjacency"]

    @property
    def shift(self) -> np.ndarray:
        if "shift" not in self._store:
            self._store["shift"] = _block_dense(self.shift_graph, *self.candidates.shape[:2])
        return self._store["shift"]

    @property
    def graph(self) -> sparse.csr_array:
        if "graph" not in self._store:
            if "edges" in self._store:  # the sparse path kept the links only
                self._store["graph"] = spatial.graph_from_edges(*self._store["edges"])
            else:
                self._store["graph"] = _block_sparse(self._built("adjacency"))
        return self._store["graph"]

    @property
    def shift_graph(self) -> sparse.csr_array:
        if "shift_graph" not in self._store:
            if "edges" in self._store:
                self._store["shift_graph"] = spatial.normalised_shift(self.graph)
            else:
                self._store["shift_graph"] = _block_sparse(self._built("shift"))
        return self._store["shift_graph"]

    @property
    def compact(self) -> bool:
        """Hand the graph on sparse: the team is larger than ``SPARSE_GRAPH_ABOVE``."""
        return sparse_path(self.team_size, SPARSE_GRAPH_ABOVE)

    @property
    def links(self) -> np.ndarray | sparse.csr_array:
        """The adjacency, dense ``(B, N, N)`` or sparse ``(B N, B N)`` by team size."""
        return self.graph if self.compact else self.adjacency


def _block_dense(matrix: sparse.csr_array, b: int, n: int) -> np.ndarray:
    out = np.zeros((b, n, n))
    coo = matrix.tocoo()
    out[coo.row // max(n, 1), coo.row % max(n, 1), coo.col % max(n, 1)] = coo.data
    return out


def _block_sparse(dense: np.ndarray) -> sparse.csr_array:
    b, n = dense.shape[:2]
    g, i, j = np.nonzero(dense)
    out = sparse.csr_array(
        (dense[g, i, j], (g * n + i, g * n + j)), shape=(b * n, b * n), dtype=float
    )
    out.sort_indices()
    return out


def sensed_intruders(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    config: PerceptionConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Field-of-view test and 3-D distances.

    A defender at ground projection ``g`` with outward normal ``n`` senses intruder ``x`` iff
    the angle between ``x - g`` and ``n`` is at most ``FOV / 2`` (for ``FOV = pi``:
    ``(x - g) . n >= 0``) and ``|x - g|`` is within the sensing range.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)`` -> sensed ``(B, N, M)`` bool and
        distance ``(B, N, M)``.
    """
    psi, phi = defenders[..., 0], defenders[..., 1]
    normal = np.stack([np.cos(psi), np.sin(psi)], axis=-1)  # (B, N, 2)
    ground = radius * np.cos(phi)[..., None] * normal
    offset = intruders[:, None, :, :] - ground[:, :, None, :]  # (B, N, M, 2)
    along = np.einsum("bnmk,bnk->bnm", offset, normal)
    ground_dist = np.hypot(offset[..., 0], offset[..., 1])
    half_fov = config.field_of_view / 2
    if half_fov >= np.pi:
        in_view = np.ones_like(along, dtype=bool)
    else:
        # cos(pi/2) is not exactly 0: compare with a tolerance so FOV = pi means along >= 0
        in_view = along >= ground_dist * np.cos(half_fov) - 1e-12 * (1 + ground_dist)
    sensed = in_view & (ground_dist <= config.sensing_range)
    sensed &= defender_alive[:, :, None] & intruder_alive[:, None, :]
    height = radius * np.sin(phi)[..., None]
    distance = np.sqrt(ground_dist**2 + height**2)
    return sensed, distance


def communication_graph(
    defenders: np.ndarray, radius: float, defender_alive: np.ndarray, config: PerceptionConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each alive defender keeps its ``N_D^f`` nearest alive defenders within ``r_c``.

    Shapes:
        defenders ``(B, N, 2)`` -> neighbours ``(B, N, F_D)`` int (nearest first, ``-1`` padded),
        neighbour_mask ``(B, N, F_D)``, adjacency ``(B, N, N)`` (symmetrised: an edge if either
        end keeps the other), shift ``(B, N, N)``.
    """
    b, n = defenders.shape[:2]
    k = min(config.n_defender_features, max(n - 1, 0))
    xyz = dome_to_cartesian(defenders, radius)
    dist = np.linalg.norm(xyz[:, :, None, :] - xyz[:, None, :, :], axis=-1)
    pair_ok = defender_alive[:, :, None] & defender_alive[:, None, :]
    pair_ok &= ~np.eye(n, dtype=bool)[None]
    pair_ok &= dist <= config.communication_range
    dist = np.where(pair_ok, dist, np.inf)
    neighbours = np.full((b, n, config.n_defender_features), -1, dtype=np.int64)
    mask = np.zeros((b, n, config.n_defender_features), dtype=bool)
    adjacency = np.zeros((b, n, n))
    if k > 0:
        # stable sort: equal distances resolve by index, so results do not depend on query order
        order = np.argsort(dist, axis=-1, kind="stable")[..., :k]
        valid = np.take_along_axis(dist, order, axis=-1) < np.inf
        neighbours[..., :k] = np.where(valid, order, -1)
        mask[..., :k] = valid
        bi, ni, _ = np.nonzero(valid)
        adjacency[bi, ni, order[valid]] = 1.0
        adjacency = np.maximum(adjacency, np.swapaxes(adjacency, 1, 2))
    return neighbours, mask, adjacency, spatial.normalised_shift(adjacency)


def candidate_slots(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    chosen: np.ndarray,
    valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate slots of the chosen intruders, clockwise (decreasing relative azimuth),
    empty slots last: indices (``-1`` empty), mask and ``[wrap(psi_A - psi_D), phi_D, r / R]``.

    Shapes: ``chosen`` and ``valid`` ``(B, N, k)`` -> ``(B, N, k)``, ``(B, N, k)``,
    ``(B, N, k, 3)``.
    """
    bi = np.arange(defenders.shape[0])[:, None, None]
    psi_a = np.arctan2(intruders[..., 1], intruders[..., 0])  # (B, M)
    rel = wrap_angle(psi_a[bi, chosen] - defenders[..., 0:1])
    order = np.argsort(np.where(valid, -rel, np.inf), axis=-1, kind="stable")
    chosen = np.take_along_axis(chosen, order, -1)
    valid = np.take_along_axis(valid, order, -1)
    rel = np.take_along_axis(rel, order, -1)
    r_slot = np.hypot(intruders[..., 0], intruders[..., 1])[bi, chosen] / radius
    slot = np.stack([rel, np.broadcast_to(defenders[..., 1:2], rel.shape), r_slot], axis=-1)
    return (
        np.where(valid, chosen, -1),
        valid.copy(),
        np.where(valid[..., None], slot, 0.0),
    )


def observe(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    config: PerceptionConfig = PerceptionConfig(),
    method: str | None = None,
) -> Observation:
    """Perception and communication of every defender (rules section 5).

    Args:
        method: ``"dense"`` (every defender against every agent, the reference), ``"sparse"``
            (tree searches, :mod:`~perimeter_defense.sim.spatial`) or ``None``: sparse above
            ``SPARSE_PERCEPTION_ABOVE`` pairs per game. Both give the same observation.

    Shapes:
        defenders ``(B, N, 2)``, intruders ``(B, M, 2)``, alive masks ``(B, N)`` and ``(B, M)``.
    """
    b, n = defenders.shape[:2]
    m = intruders.shape[1]
    f = config.n_intruder_features
    if method is None:
        method = "sparse" if sparse_path(n * m, SPARSE_PERCEPTION_ABOVE) else "dense"
    if method not in ("dense", "sparse"):
        raise PerimeterDefenseError(f"method must be dense or sparse; got {method!r}")
    store: dict = {
        "sensing_inputs": (defenders, intruders, radius, defender_alive, intruder_alive, config)
    }
    candidates = np.full((b, n, f), -1, dtype=np.int64)
    mask = np.zeros((b, n, f), dtype=bool)
    features = np.zeros((b, n, f, 3))
    k = min(f, m)
    if k > 0 and n > 0:
        if method == "dense":
            sensed, distance = sensed_intruders(
                defenders, intruders, radius, defender_alive, intruder_alive, config
            )
            store["sensed"] = sensed
            masked = np.where(sensed, distance, np.inf)
            nearest = np.argsort(masked, axis=-1, kind="stable")[..., :k]  # (B, N, k)
            valid = np.take_along_axis(masked, nearest, axis=-1) < np.inf
        else:
            nearest, valid = spatial.nearest_sensed(
                defenders,
                intruders,
                radius,
                defender_alive,
                intruder_alive,
                config.field_of_view,
                config.sensing_range,
                k,
            )
        candidates[..., :k], mask[..., :k], features[..., :k, :] = candidate_slots(
            defenders, intruders, radius, nearest, valid
        )
    if method == "dense":
        neighbours, n_mask, adjacency, shift = communication_graph(
            defenders, radius, defender_alive, config
        )
        store["adjacency"], store["shift"] = adjacency, shift
    else:
        neighbours, n_mask, store["edges"] = spatial.neighbour_lists(
            defenders,
            radius,
            defender_alive,
            config.n_defender_features,
            config.communication_range,
        )
    xyz = dome_to_cartesian(defenders, radius)
    safe = np.maximum(neighbours, 0)
    rel_xyz = xyz[np.arange(b)[:, None, None], safe] - xyz[:, :, None, :]
    scale = max(config.communication_range, 1e-12)
    d_features = np.where(n_mask[..., None], rel_xyz / scale, 0.0)
    return Observation(candidates, mask, features, neighbours, n_mask, d_features, store)


#: How a defender picks its ``N_A^f`` candidates among the intruders it senses: the nearest
#: (paper section 3.2), those nearest its own azimuth, or ``mixed``: its ``N_A^f // 2``
#: nearest, then the others nearest its azimuth (the urgent threats and the far targets).
#: At the default density the expert's target of a defender is among its ten nearest sensed
#: intruders 7 % of the time at N = 1000 and among the ten nearest in azimuth 66 % (seed
#: 30000, the game's start; scripts/candidate_rank_study.py): a defender high on the dome
#: reaches far intruders in time, so distance ranks them late.
CANDIDATE_ORDERS = ("distance", "azimuth", "mixed")
#: Under ``mixed``, the share of the candidate slots that go to the nearest intruders.
MIXED_NEAREST = 0.5


def nearest_in_azimuth_reference(
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    config: PerceptionConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``N_A^f`` sensed intruders nearest each defender's azimuth, by the obvious dense
    sort (ties: lower index); the reference of :func:`~.spatial.nearest_in_azimuth`.

    Shapes: ``(B, N, 2)``, ``(B, M, 2)`` -> two ``(B, N, min(N_A^f, M))`` arrays.
    """
    sensed, _ = sensed_intruders(
        defenders, intruders, radius, defender_alive, intruder_alive, config
    )
    psi_a = np.arctan2(intruders[..., 1], intruders[..., 0])
    gap = np.abs(wrap_angle(psi_a[:, None, :] - defenders[..., 0:1]))
    key = np.where(sensed, gap, np.inf)
    k = min(config.n_intruder_features, intruders.shape[1])
    chosen = np.argsort(key, axis=-1, kind="stable")[..., :k]
    valid = np.take_along_axis(key, chosen, axis=-1) < np.inf
    return np.where(valid, chosen, 0), valid


def merge_candidates(
    first: np.ndarray, first_valid: np.ndarray, then: np.ndarray, then_valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``first``, then the entries of ``then`` not already in it, in order, up to
    ``then``'s width. Shapes: ``(B, N, a)`` and ``(B, N, k)`` (``a <= k``) -> ``(B, N, k)``."""
    k, a = then.shape[-1], first.shape[-1]
    seen = ((then[..., :, None] == first[..., None, :]) & first_valid[..., None, :]).any(-1)
    fresh = then_valid & ~seen
    # the fresh entries of `then` first, in their order: a stable sort on "not fresh"
    order = np.argsort(~fresh, axis=-1, kind="stable")
    rest = np.take_along_axis(then, order, -1)[..., : k - a]
    rest_valid = np.take_along_axis(fresh, order, -1)[..., : k - a]
    return (
        np.concatenate([first, rest], -1),
        np.concatenate([first_valid, rest_valid], -1),
    )


def with_candidates(
    observation: Observation,
    order: str,
    defenders: np.ndarray,
    intruders: np.ndarray,
    radius: float,
    defender_alive: np.ndarray,
    intruder_alive: np.ndarray,
    config: PerceptionConfig,
) -> Observation:
    """``observation`` with its candidates picked by ``order`` (one of
    :data:`CANDIDATE_ORDERS`); the graph and the sensing are unchanged."""
    if order not in CANDIDATE_ORDERS:
        raise PerimeterDefenseError(
            f"candidate order must be one of {', '.join(CANDIDATE_ORDERS)}; got {order!r}"
        )
    if order == "distance":
        return observation
    b, n, f = observation.candidates.shape
    k = min(f, intruders.shape[1])
    candidates = np.full((b, n, f), -1, dtype=np.int64)
    mask = np.zeros((b, n, f), dtype=bool)
    features = np.zeros((b, n, f, 3))
    if k > 0 and n > 0:
        args = (defenders, intruders, radius, defender_alive, intruder_alive)
        sensing = (config.field_of_view, config.sensing_range)
        chosen, valid = spatial.nearest_in_azimuth(*args, *sensing, k)
        if order == "mixed":
            near = int(k * MIXED_NEAREST)
            nearest, near_valid = spatial.nearest_sensed(*args, *sensing, near)
            chosen, valid = merge_candidates(nearest, near_valid, chosen, valid)
        candidates[..., :k], mask[..., :k], features[..., :k, :] = candidate_slots(
            defenders, intruders, radius, chosen, valid
        )
    return replace(
        observation, candidates=candidates, candidate_mask=mask, intruder_features=features
    )


def perceived(observation: Observation) -> np.ndarray:
    """``(B, N, M)`` bool: the intruder is one of the defender's ``N_A^f`` candidates."""
    b, n, m = observation.sensed.shape
    out = np.zeros((b, n, m + 1), dtype=bool)
    bi, ni, _ = np.indices(observation.candidates.shape)
    out[bi, ni, np.where(observation.candidate_mask, observation.candidates, m)] = True
    return out[..., :m]


def khop_perceived(observation: Observation, hops: int) -> np.ndarray:
    """Intruders among the candidates of the defender or of any defender within ``hops`` hops.

    This is the local information of paper section 5.3.1: each defender's perception ``Z_i``
    (its ``N_A^f`` nearest sensed intruders), pooled over its K-hop neighbourhood.

    Shapes:
        returns ``(B, N, M)`` bool.
    """
    adjacency = observation.adjacency
    n = adjacency.shape[1]
    reach = np.broadcast_to(np.eye(n), adjacency.shape).copy()
    step = adjacency + np.eye(n)[None]
    for _ in range(hops):
        reach = np.minimum(reach @ step, 1.0)
    return (reach @ perceived(observation).astype(float)) > 0


def candidate_matrix(observation: Observation, m: int) -> sparse.csr_array:
    """The candidates as a sparse ``(B N, M)`` 0/1 matrix (the sparse :func:`perceived`)."""
    b, n, f = observation.candidates.shape
    rows = np.repeat(np.arange(b * n), f)
    keep = observation.candidate_mask.ravel()
    out = sparse.csr_array(
        (np.ones(int(keep.sum())), (rows[keep], observation.candidates.ravel()[keep])),
        shape=(b * n, m),
    )
    out.sum_duplicates()
    out.sort_indices()
    return out


def khop_reach(observation: Observation, hops: int, m: int) -> sparse.csr_array:
    """:func:`khop_perceived` as a sparse ``(B N, M)`` 0/1 CSR matrix (sorted indices).

    ``(I + A)`` applied ``hops`` times to the candidate matrix, on the sparse graph: the cost
    is the size of the K-hop neighbourhoods, not ``N^2``.
    """
    reach = candidate_matrix(observation, m)
    graph = observation.graph
    step = (graph + sparse.eye_array(graph.shape[0], format="csr")).tocsr()
    step.data[:] = 1.0
    for _ in range(hops):
        reach = (step @ reach).tocsr()
        reach.data[:] = 1.0
    reach.sort_indices()
    return reach
