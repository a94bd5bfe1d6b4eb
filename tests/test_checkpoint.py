"""Checkpoints that load but disagree with themselves are refused in one line, before use."""

from __future__ import annotations

import pytest
import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.checkpoint import load_checkpoint, save_checkpoint
from perimeter_defense.learn.paths import default_checkpoint


def _variant(tmp_path, change):
    data = torch.load(default_checkpoint("gnn-paper"), weights_only=True)
    change(data)
    path = tmp_path / "variant.pt"
    save_checkpoint(path, data)
    return path


def _set(section, key, value):
    def change(data):
        data[section][key] = value

    return change


def _nan(data):
    name = next(iter(data["state_dict"]))
    data["state_dict"][name] = torch.full_like(data["state_dict"][name], float("nan"))


@pytest.mark.parametrize(
    "change, message",
    [
        (_set("perception", "n_intruder_features", 3), "n_intruder_features=3"),
        (lambda d: d.pop("perception"), "lacks perception"),
        (_set("model_config", "hops", 200_000), "hops must lie in"),
        (_set("model_config", "mlp_hidden", [300_000, 300_000]), "mlp_hidden must hold"),
        (_nan, "not finite"),
        (_set("feature_config", "payoff_feature", False), "inputs but its perception"),
    ],
)
def test_a_self_contradicting_checkpoint_is_one_line(tmp_path, change, message):
    path = _variant(tmp_path, change)
    with pytest.raises(PerimeterDefenseError, match=message) as info:
        load_checkpoint(path)
    assert "\n" not in str(info.value) and len(str(info.value)) < 500


def test_only_regular_files_of_bounded_size_are_read(tmp_path):
    import os

    fifo = tmp_path / "fifo.pt"
    os.mkfifo(fifo)
    with pytest.raises(PerimeterDefenseError, match="not a regular file"):
        load_checkpoint(fifo)
    with pytest.raises(PerimeterDefenseError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_a_pickle_bomb_of_empty_lists_is_refused_before_unpickling(tmp_path):
    """A small checkpoint whose data.pkl is megabytes of EMPTY_LIST opcodes (each a Python
    list once unpickled) is refused from its declared size, before torch reads it."""
    import resource
    import time
    import zipfile

    path = tmp_path / "bomb.pt"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("archive/data.pkl", b"\x80\x02" + b"]" * (32 << 20) + b".")
        archive.writestr("archive/version", "3\n")
    assert path.stat().st_size < 100_000
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    with pytest.raises(PerimeterDefenseError, match="pickle"):
        load_checkpoint(path)
    assert time.perf_counter() - start < 5
    grown_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown_kb < 200_000


def _peak_growth_kb(action) -> int:
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    action()
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before


@pytest.mark.parametrize("shipped", ["gnn-paper", "gnn"])
def test_an_expanded_weight_is_refused_from_its_storage_before_any_scan(tmp_path, shipped):
    """A weight saved as ``torch.zeros(1).expand(2**28)`` is 4 bytes on disk and a gigabyte
    once scanned: both loaders refuse it from its sizes, at once and in bounded memory."""
    import time

    from perimeter_defense.learn.coordination import load_coord

    data = torch.load(default_checkpoint(shipped), weights_only=True)
    name = next(iter(data["state_dict"]))
    data["state_dict"][name] = torch.zeros(1).expand(2**28)
    path = tmp_path / "expanded.pt"
    save_checkpoint(path, data)
    assert path.stat().st_size < 1_000_000
    loader = load_checkpoint if shipped == "gnn-paper" else load_coord
    start = time.perf_counter()

    def load() -> None:
        with pytest.raises(PerimeterDefenseError, match="expanded or overlapping") as info:
            loader(path)
        assert "\n" not in str(info.value) and name in str(info.value)

    assert _peak_growth_kb(load) < 200_000
    assert time.perf_counter() - start < 5


def test_views_of_one_storage_count_each_time(tmp_path):
    data = torch.load(default_checkpoint("gnn-paper"), weights_only=True)
    storage = torch.zeros(1 << 20)  # 4 MiB, written once
    data["views"] = [storage[:] for _ in range(100)]  # 400 MiB of elements to scan
    path = tmp_path / "views.pt"
    save_checkpoint(path, data)
    with pytest.raises(PerimeterDefenseError, match="span more than"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    "change, message",
    [
        (_set("model_config", "mlp_hidden", [16, 9]), r"'encoder.2.weight' has shape \[8, 16\]"),
        (lambda d: d["state_dict"].update(extra=torch.zeros(3)), "no use for 'extra'"),
        (lambda d: d["state_dict"].pop("readout.bias"), "lacks 'readout.bias'"),
        (_set("model_config", "mlp_hidden", [4096] * 25), "403,551,658 weights, over the limit"),
        (_set("model_config", "mlp_hidden", [8] * 100_000), "at most 64 layers; got 100,000"),
    ],
)
def test_a_configuration_that_its_weights_do_not_fill_is_refused_before_building(
    tmp_path, change, message
):
    """The declared network is compared with the weights (names, shapes, size) before it is
    built: a configuration of gigabytes or of 100,000 layers costs nothing to refuse."""
    import time

    path = _variant(tmp_path, change)
    start = time.perf_counter()

    def load() -> None:
        with pytest.raises(PerimeterDefenseError, match=message) as info:
            load_checkpoint(path)
        assert "\n" not in str(info.value)

    assert _peak_growth_kb(load) < 200_000
    assert time.perf_counter() - start < 5


def test_the_coordination_check_compares_a_network_built_on_the_meta_device():
    from perimeter_defense.learn.checkpoint import check_state_tensors
    from perimeter_defense.learn.models import ModelConfig, build_model

    config = ModelConfig()
    state = build_model(config).state_dict()
    assert check_state_tensors(state, "state_dict", lambda: build_model(config)) is state
    wide = ModelConfig(mlp_hidden=(1024, 1024), filter_channels=(1024, 1024))
    with pytest.raises(PerimeterDefenseError, match="configuration gives"):
        check_state_tensors(state, "state_dict", lambda: build_model(wide))
    with pytest.raises(PerimeterDefenseError, match="must map names to tensors"):
        check_state_tensors([1, 2], "state_dict")
