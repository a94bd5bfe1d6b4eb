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
