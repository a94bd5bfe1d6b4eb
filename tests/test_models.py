import numpy as np
import pytest
import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.models import (
    GraphFilter,
    ModelConfig,
    block_diagonal_shift,
    build_model,
    pad_games,
)


def _random_shift(rng, n, p=0.3):
    a = (rng.random((n, n)) < p).astype(np.float32)
    a = np.triu(a, 1)
    a = a + a.T
    d = a.sum(1)
    inv = np.where(d > 0, 1 / np.sqrt(np.maximum(d, 1e-12)), 0)
    return (inv[:, None] * a * inv[None, :]).astype(np.float32)


def _dense_reference(layer, x, s):
    out = layer.bias.detach().clone().expand(x.shape[0], -1).clone()
    for k, tap in enumerate(layer.taps):
        out = out + torch.linalg.matrix_power(s, k) @ x @ tap.weight.detach().T
    return out


@pytest.mark.parametrize("hops", [0, 1, 3])
def test_graph_filter_equals_tagconv_and_dense_reference(hops):
    tg = pytest.importorskip("torch_geometric.nn")
    rng = np.random.default_rng(hops)
    torch.manual_seed(hops)
    for n in (1, 5, 23):
        s = torch.from_numpy(_random_shift(rng, n))
        x = torch.randn(n, 6)
        layer = GraphFilter(6, 4, hops)
        with torch.no_grad():
            layer.bias.normal_()
        ref = tg.TAGConv(6, 4, K=hops, normalize=False)
        with torch.no_grad():
            for lin, tap in zip(ref.lins, layer.taps):
                lin.weight.copy_(tap.weight)
            ref.bias.copy_(layer.bias)
        src, dst = torch.nonzero(s, as_tuple=True)
        expected = ref(x, torch.stack([src, dst]), s[src, dst])
        got = layer(x[None], s[None])[0]
        torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(got, _dense_reference(layer, x, s), atol=1e-5, rtol=1e-5)


def test_sparse_block_diagonal_equals_padded_dense_batches():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    sizes = [3, 8, 1, 12]
    shifts = [_random_shift(rng, n) for n in sizes]
    xs = [rng.normal(size=(n, 62)).astype(np.float32) for n in sizes]
    masks = [rng.random((n, 10)) < 0.6 for n in sizes]
    model = build_model(ModelConfig(hops=2)).eval()
    batch = pad_games(xs, shifts, masks)
    dense = model(batch.x, batch.shift, batch.candidate_mask)
    flat = model(
        torch.from_numpy(np.concatenate(xs)),
        block_diagonal_shift(shifts),
        torch.from_numpy(np.concatenate(masks)),
    )
    torch.testing.assert_close(dense[batch.valid], flat, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("kind", ["gnn", "mlp"])
def test_model_is_equivariant_to_relabelling_defenders(kind):
    rng = np.random.default_rng(1)
    torch.manual_seed(1)
    n = 15
    model = build_model(ModelConfig(kind=kind)).eval()
    s = torch.from_numpy(_random_shift(rng, n, 0.4))[None]
    x = torch.randn(1, n, 62)
    m = torch.from_numpy(rng.random((1, n, 10)) < 0.7)
    perm = torch.from_numpy(rng.permutation(n))
    out = model(x, s, m)
    out_p = model(x[:, perm], s[:, perm][:, :, perm], m[:, perm])
    torch.testing.assert_close(out_p, out[:, perm], atol=1e-5, rtol=1e-5)


def test_padded_slots_never_win():
    torch.manual_seed(2)
    model = build_model(ModelConfig())
    with torch.no_grad():
        model.readout.bias.copy_(torch.linspace(100, -100, 10))  # favour the first slots
    x = torch.randn(64, 10, 62) * 10
    mask = torch.rand(64, 10, 10) < 0.3
    mask[..., 0] = False
    mask[0, 0, :] = False
    mask[0, 0, 9] = True
    logits = model(x, torch.zeros(64, 10, 10), mask)
    win = logits.argmax(-1)
    has = mask.any(-1)
    assert torch.gather(mask, -1, win[..., None])[..., 0][has].all()
    assert win[0, 0] == 9


def test_mlp_does_not_communicate():
    torch.manual_seed(3)
    model = build_model(ModelConfig(kind="mlp", hops=3)).eval()
    x = torch.randn(1, 6, 62)
    m = torch.ones(1, 6, 10, dtype=torch.bool)
    a = model(x, torch.zeros(1, 6, 6), m)
    b = model(x, torch.rand(1, 6, 6), m)
    torch.testing.assert_close(a, b)
    assert sum(p.numel() for p in model.parameters()) < sum(
        p.numel() for p in build_model(ModelConfig(kind="gnn", hops=3)).parameters()
    )


def test_bad_model_config_is_an_error():
    with pytest.raises(PerimeterDefenseError):
        ModelConfig(kind="cnn")
    with pytest.raises(PerimeterDefenseError):
        ModelConfig(hops=-1)
    cfg = ModelConfig(hops=2)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg


def test_the_counted_weights_are_the_built_ones_and_bounded():
    from perimeter_defense.learn.models import MAX_LAYERS, MAX_PARAMETERS

    for config in (ModelConfig(), ModelConfig(kind="mlp", mlp_hidden=(5, 7, 9), hops=2)):
        built = sum(p.numel() for p in build_model(config).parameters())
        assert config.parameter_count == built
    with pytest.raises(PerimeterDefenseError, match=f"at most {MAX_LAYERS} layers"):
        ModelConfig(filter_channels=(8,) * (MAX_LAYERS + 1))
    with pytest.raises(PerimeterDefenseError, match=f"over the limit of {MAX_PARAMETERS:,}"):
        ModelConfig(mlp_hidden=(4096,) * 3)
