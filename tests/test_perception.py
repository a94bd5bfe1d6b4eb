"""Perception and communication against a per-defender loop written the obvious way."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense import PerceptionConfig, PerimeterDefenseError, observe, sample_scenario
from perimeter_defense.sim.geometry import dome_to_cartesian, wrap_angle
from perimeter_defense.sim.perception import khop_perceived, perceived


def reference_candidates(defender, intruders, radius, config):
    """One defender: sensed intruders, nearest F_A, numbered clockwise."""
    psi, phi = defender
    normal = np.array([np.cos(psi), np.sin(psi)])
    ground = radius * np.cos(phi) * normal
    xyz = dome_to_cartesian(np.asarray(defender), radius)
    found = []
    for j, x in enumerate(intruders):
        if np.dot(x - ground, normal) >= 0:
            found.append((np.linalg.norm(np.append(x, 0.0) - xyz), j))
    found.sort()
    nearest = [j for _, j in found[: config.n_intruder_features]]
    rel = {j: wrap_angle(np.arctan2(intruders[j, 1], intruders[j, 0]) - psi) for j in nearest}
    return sorted(nearest, key=lambda j: -rel[j])


def reference_neighbours(defenders, radius, config):
    xyz = dome_to_cartesian(defenders, radius)
    out = []
    for i in range(len(defenders)):
        d = [(np.linalg.norm(xyz[j] - xyz[i]), j) for j in range(len(defenders)) if j != i]
        d = sorted(x for x in d if x[0] <= config.communication_range)
        out.append([j for _, j in d[: config.n_defender_features]])
    return out


@pytest.mark.parametrize("n, m", [(10, 10), (20, 30), (3, 15)])
def test_observation_matches_the_per_defender_loop(n, m):
    s = sample_scenario(n, m, seed=n + m, games=2)
    config = PerceptionConfig()
    alive_d = np.ones((2, n), dtype=bool)
    alive_a = np.ones((2, m), dtype=bool)
    obs = observe(s.defenders, s.intruders, s.radius, alive_d, alive_a, config)
    for b in range(2):
        neighbours = reference_neighbours(s.defenders[b], s.radius, config)
        for i in range(n):
            expected = reference_candidates(s.defenders[b, i], s.intruders[b], s.radius, config)
            got = obs.candidates[b, i][obs.candidate_mask[b, i]].tolist()
            assert got == expected
            assert obs.neighbours[b, i][obs.neighbour_mask[b, i]].tolist() == neighbours[i]
            for slot, j in enumerate(got):
                rel = wrap_angle(
                    np.arctan2(s.intruders[b, j, 1], s.intruders[b, j, 0]) - s.defenders[b, i, 0]
                )
                r = np.hypot(*s.intruders[b, j]) / s.radius
                np.testing.assert_allclose(
                    obs.intruder_features[b, i, slot], [rel, s.defenders[b, i, 1], r]
                )
        # adjacency: symmetric, an edge where either end keeps the other
        a = obs.adjacency[b]
        np.testing.assert_array_equal(a, a.T)
        for i in range(n):
            for j in neighbours[i]:
                assert a[i, j] == 1 and a[j, i] == 1


def test_padding_and_dead_agents_are_masked():
    s = sample_scenario(6, 4, seed=1)
    alive_d = np.array([[True, True, False, True, True, True]])
    alive_a = np.array([[True, False, True, True]])
    obs = observe(s.defenders, s.intruders, s.radius, alive_d, alive_a)
    assert not obs.candidate_mask[0, 2].any() and not obs.neighbour_mask[0, 2].any()
    assert 1 not in obs.candidates[0].ravel().tolist()
    assert (obs.candidates[~obs.candidate_mask] == -1).all()
    assert (obs.intruder_features[~obs.candidate_mask] == 0).all()
    assert (obs.defender_features[~obs.neighbour_mask] == 0).all()
    assert obs.adjacency[0, 2].sum() == 0 and obs.adjacency[0, :, 2].sum() == 0


def test_shift_operator_is_symmetrically_normalised():
    s = sample_scenario(40, seed=2)
    obs = observe(
        s.defenders, s.intruders, s.radius, np.ones((1, 40), bool), np.ones((1, 40), bool)
    )
    a, shift = obs.adjacency[0], obs.shift[0]
    degree = a.sum(1)
    for i, j in zip(*np.nonzero(a)):
        assert shift[i, j] == pytest.approx(1 / np.sqrt(degree[i] * degree[j]))
    assert np.abs(np.linalg.eigvalsh(shift)).max() <= 1 + 1e-9


def test_field_of_view_faces_outward():
    # defender at azimuth 0: an intruder behind it (x < ground projection) is not sensed
    defenders = np.array([[[0.0, 0.0]]])
    intruders = np.array([[[3.0, 0.0], [-3.0, 0.0], [1.0, 2.0]]])
    obs = observe(defenders, intruders, 1.0, np.ones((1, 1), bool), np.ones((1, 3), bool))
    assert obs.sensed[0, 0].tolist() == [True, False, True]
    narrow = PerceptionConfig(field_of_view=np.pi / 2)
    obs = observe(defenders, intruders, 1.0, np.ones((1, 1), bool), np.ones((1, 3), bool), narrow)
    assert obs.sensed[0, 0].tolist() == [True, False, False]


def test_khop_reaches_further_with_more_hops():
    s = sample_scenario(30, seed=4)
    obs = observe(
        s.defenders, s.intruders, s.radius, np.ones((1, 30), bool), np.ones((1, 30), bool)
    )
    own = perceived(obs)
    counts = [khop_perceived(obs, k).sum() for k in range(4)]
    assert counts[0] == own.sum()
    assert counts == sorted(counts)
    assert (khop_perceived(obs, 2) >= own).all()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"field_of_view": 0.0},
        {"sensing_range": -1.0},
        {"n_intruder_features": 0},
        {"hops": -1},
        {"communication_range": float("nan")},
    ],
)
def test_bad_perception_settings_are_rejected(kwargs):
    with pytest.raises(PerimeterDefenseError):
        PerceptionConfig(**kwargs)


def test_the_graph_shift_is_one_normalisation_dense_and_sparse():
    """D^-1/2 A D^-1/2, the same on the dense path, the sparse path and the learning inputs."""
    from scipy import sparse

    from perimeter_defense.sim.spatial import normalised_shift

    rng = np.random.default_rng(0)
    a = (rng.random((2, 12, 12)) < 0.25).astype(float)
    a = np.maximum(a, np.swapaxes(a, 1, 2))
    a[:, np.arange(12), np.arange(12)] = 0
    a[0, 3, :] = a[0, :, 3] = 0  # a defender alone: a zero row
    dense = normalised_shift(a)
    assert np.allclose(dense, np.swapaxes(dense, 1, 2)) and not dense[0, 3].any()
    assert np.abs(np.linalg.eigvalsh(dense)).max() <= 1 + 1e-12
    block = sparse.csr_array(sparse.block_diag([a[0], a[1]]))
    block.sort_indices()
    assert np.allclose(normalised_shift(block).toarray()[:12, :12], dense[0])
    assert np.allclose(normalised_shift(block).toarray()[12:, 12:], dense[1])
