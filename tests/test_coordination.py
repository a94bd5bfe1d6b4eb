"""The learned coordination policy (gnn): locality, checkpoints, DAgger plumbing."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perimeter_defense.learn.coordination import (  # noqa: E402
    CoordConfig,
    CoordinationNetwork,
    coord_inputs,
    save_coord,
)
from perimeter_defense.learn.coordination_policy import CoordinationPolicy  # noqa: E402
from perimeter_defense.learn.dagger import collect, train_model  # noqa: E402
from perimeter_defense.policies.expert import ExpertPolicy  # noqa: E402
from perimeter_defense.policies.registry import make_policy  # noqa: E402
from perimeter_defense.sim.game import Game  # noqa: E402
from perimeter_defense.sim.scenarios import sample_scenario  # noqa: E402


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    model = CoordinationNetwork(CoordConfig(hidden=16, message=8, rounds=3))
    path = tmp_path_factory.mktemp("coord") / "coord.pt"
    save_coord(model, path)
    return path


def hops_from(adjacency: np.ndarray, i: int) -> np.ndarray:
    n = adjacency.shape[0]
    dist = np.full(n, np.inf)
    dist[i] = 0
    frontier = [i]
    d = 0
    while frontier:
        d += 1
        nxt = [k for j in frontier for k in np.flatnonzero(adjacency[j]) if dist[k] == np.inf]
        for k in nxt:
            dist[k] = d
        frontier = list(set(nxt))
    return dist


def test_decision_ignores_agents_beyond_k_hops(checkpoint):
    """Moving a defender more than K = rounds hops away does not change a defender's logits."""
    game = Game(sample_scenario(100, seed=3))
    policy = CoordinationPolicy(checkpoint)
    policy.reset(game, np.random.default_rng(0))
    logits, obs, _ = policy.logits(game)
    adjacency = obs.adjacency[0]
    checked = 0
    for i in range(0, 100, 7):
        dist = hops_from(adjacency, i)
        far = np.flatnonzero(dist > 3)
        if far.size == 0:
            continue
        moved = Game(sample_scenario(100, seed=3))
        moved.defenders[0, far, 0] += 1e-4  # a tiny move that keeps the graph as it is
        after, obs2, _ = policy.logits(moved)
        assert np.array_equal(obs2.adjacency, obs.adjacency)
        np.testing.assert_allclose(after[i], logits[i], rtol=0, atol=1e-5)
        checked += 1
    assert checked > 0


def test_policy_plays_and_holds_no_dead_targets(checkpoint):
    game = Game(sample_scenario(10, seed=1, games=2))
    policy = make_policy("gnn", checkpoint=checkpoint, allow_hold=False)
    policy.reset(game, np.random.default_rng(0))
    targets = policy.act(game)
    assert targets.shape == (2, 10)
    assert ((targets >= -1) & (targets < 10)).all()


def test_collect_and_train_smoke(checkpoint):
    data = collect(ExpertPolicy(), 10, games=2, seed=5, record_every=50, replan_every=10)
    assert data["label"].shape[1] == 10 and data["cand"].shape[2:] == (10, 9)
    model, info = train_model({10: data}, CoordConfig(hidden=16, message=8), epochs=1, log=None)
    assert len(info["history"]) == 1
    x, _ = coord_inputs(Game(sample_scenario(10, seed=0)), None)
    assert model(**x.torch()).shape == (10, 11)


@pytest.mark.parametrize(
    "n, seed, wide, defender_rounds",
    [(5, 0, False, 0), (40, 1, False, 0), (150, 2, False, 0), (40, 3, True, 2), (150, 4, False, 1)],
)
def test_fused_inference_equals_the_reference_forward(n, seed, wide, defender_rounds):
    """decide() regroups forward(); on random weights and states both give the same logits."""
    torch.manual_seed(seed)
    config = CoordConfig(
        hidden=24, message=12, rounds=3, wide=wide, defender_rounds=defender_rounds
    )
    model = CoordinationNetwork(config).eval()
    game = Game(sample_scenario(n, seed=seed, games=2))
    rng = np.random.default_rng(seed)
    game.intruder_alive[rng.random(game.intruder_alive.shape) < 0.2] = False
    game.defender_alive[rng.random(game.defender_alive.shape) < 0.2] = False
    x, _ = coord_inputs(game, None, wide=wide)
    with torch.no_grad():
        ref = model(**x.torch())
    fast = model.decide(**x.torch())
    np.testing.assert_allclose(fast.numpy(), ref.numpy(), rtol=1e-4, atol=1e-4)
    assert torch.equal(fast.argmax(-1), ref.argmax(-1))


def test_fused_inference_follows_new_weights():
    """decide() keeps its folded weights only while the parameters stay as they were."""
    torch.manual_seed(5)
    model = CoordinationNetwork(CoordConfig(hidden=16, message=8, rounds=2)).eval()
    x, _ = coord_inputs(Game(sample_scenario(20, seed=5)), None)
    model.decide(**x.torch())
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.5)
        ref = model(**x.torch())
    np.testing.assert_allclose(model.decide(**x.torch()).numpy(), ref.numpy(), atol=1e-4)
    # a parameter replaced by a new tensor (not changed in place) is seen too
    edge = model.edge[0][0]
    edge.weight = torch.nn.Parameter(torch.randn_like(edge.weight))
    with torch.no_grad():
        ref = model(**x.torch())
    np.testing.assert_allclose(model.decide(**x.torch()).numpy(), ref.numpy(), atol=1e-4)


def test_shipped_network_decides_the_same_on_both_paths():
    policy = CoordinationPolicy()
    game = Game(sample_scenario(100, seed=4))
    cfg = policy.model.config
    x, _ = coord_inputs(game, None, lengths=cfg.lengths, breaching=cfg.breaching_feature)
    with torch.no_grad():
        ref = policy.model(**x.torch())
    assert torch.equal(policy.model.decide(**x.torch()).argmax(-1), ref.argmax(-1))


def test_decision_rate_reuses_the_last_logits_between_decisions(checkpoint):
    """With decide_every = k, a call within k steps of the last decision keeps each defender's
    target unless that target is gone; then it takes its best surviving candidate."""
    game = Game(sample_scenario(20, seed=2))
    policy = CoordinationPolicy(checkpoint, decide_every=10)
    policy.reset(game, np.random.default_rng(0))
    first = policy.act(game)
    for _ in range(3):
        game.step(first)
    again = policy.act(game)
    np.testing.assert_array_equal(again, first)
    gone = first[0, first[0] >= 0][0]
    game.intruder_alive[0, gone] = False
    after = policy.act(game)
    assert not (after[0] == gone).any()
    kept = (first[0] != gone) & game.defender_alive[0]
    np.testing.assert_array_equal(after[0, kept], first[0, kept])
    with pytest.raises(Exception, match="decide_every"):
        CoordinationPolicy(checkpoint, decide_every=0)


@pytest.mark.parametrize("n", [10, 90])
def test_lengths_in_metres_are_the_radius_inputs_times_r(n):
    """``lengths="metres"`` gives the same picture as ``"radius"`` with every length times
    ``R`` (the intruder's distance as ``r - R``, the perimeter's distance): at N = 10, R = 1."""
    game = Game(sample_scenario(n, seed=2))
    r = game.radius
    metres, _ = coord_inputs(game, None, lengths="metres")
    radius, _ = coord_inputs(game, None, lengths="radius")
    m = metres.cmask
    assert np.array_equal(m, radius.cmask)
    for k in (0, 1, 4, 5, 8):  # R dpsi, R phi_D, local x, local y, breaching arc
        np.testing.assert_allclose(metres.cand[..., k][m], r * radius.cand[..., k][m], atol=1e-4)
    np.testing.assert_allclose(metres.cand[..., 2][m], r * radius.cand[..., 2][m] - r, atol=1e-4)
    np.testing.assert_allclose(metres.cand[..., 3][m], r * radius.cand[..., 3][m], atol=1e-4)
    np.testing.assert_allclose(metres.cpos, r * radius.cpos, atol=1e-4)
    np.testing.assert_array_equal(metres.cand[..., 6:8], radius.cand[..., 6:8])


def test_a_network_saved_before_the_lengths_field_reads_lengths_over_r(tmp_path):
    from perimeter_defense.learn.coordination import load_coord

    model = CoordinationNetwork(CoordConfig(hidden=8, message=4, rounds=1, lengths="radius"))
    path = tmp_path / "old.pt"
    save_coord(model, path)
    data = torch.load(path, weights_only=False)
    del data["config"]["lengths"]
    torch.save(data, path)
    assert load_coord(path)[0].config.lengths == "radius"
    with pytest.raises(Exception, match="lengths"):
        CoordConfig(lengths="feet")


def test_a_configuration_its_weights_do_not_fill_is_refused_before_building(tmp_path):
    """hidden = 4096 with 16 rounds would build about 6 GB; the weights are checked first."""
    import time

    from perimeter_defense.learn.coordination import CHECKPOINT_FORMAT, load_coord

    small = CoordinationNetwork(CoordConfig(hidden=8, message=4, rounds=1))
    config = {**small.config.to_dict(), "hidden": 4096, "rounds": 16}
    path = tmp_path / "big.pt"
    torch.save(
        {"format": CHECKPOINT_FORMAT, "config": config, "state_dict": small.state_dict()}, path
    )
    t0 = time.perf_counter()
    with pytest.raises(Exception, match="state_dict"):
        load_coord(path)
    assert time.perf_counter() - t0 < 5
