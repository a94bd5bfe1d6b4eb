import json

import numpy as np
import pytest

from perimeter_defense.datagen import (
    MANIFEST,
    DatagenConfig,
    generate,
    load_split,
    make_shard,
    read_manifest,
    summary_lines,
)
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.features import LABELLED


def _digests(folder):
    m = read_manifest(folder)
    return {name: {k: v["sha256"] for k, v in part["shards"].items()}
            for name, part in m["parts"].items()}


def test_resumed_generation_equals_uninterrupted(tmp_path):
    config = DatagenConfig(samples=50, shard_size=12, team_size=4, seed=5)
    generate(config, tmp_path / "full")
    part = generate(config, tmp_path / "resumed", max_new_shards=2)  # interrupted
    assert not part["complete"]
    (tmp_path / "resumed" / "initial-n4-00001.npz").unlink()  # a lost shard is rewritten
    part = generate(config, tmp_path / "resumed", workers=2)
    assert part["complete"]
    assert _digests(tmp_path / "full") == _digests(tmp_path / "resumed")
    full = json.loads((tmp_path / "full" / MANIFEST).read_text())
    resumed = json.loads((tmp_path / "resumed" / MANIFEST).read_text())
    assert full == resumed
    # a second run over a complete dataset changes nothing
    generate(config, tmp_path / "full")
    assert _digests(tmp_path / "full") == _digests(tmp_path / "resumed")


def test_shard_is_a_pure_function_of_seed_and_index():
    config = DatagenConfig(samples=30, shard_size=10, team_size=3, seed=1)
    a, b = make_shard(config, 1), make_shard(config, 1)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    c = make_shard(config, 2)
    assert not np.array_equal(a["defenders"], c["defenders"])


def test_counts_split_and_labels(tmp_path):
    config = DatagenConfig(samples=100, shard_size=50, team_size=6)
    part = generate(config, tmp_path)
    t = part["totals"]
    assert t["samples"] == 100
    assert (t["train_samples"], t["val_samples"], t["test_samples"]) == (60, 20, 20)
    assert t["defenders"] == t["labelled"] + t["no_target"] + t["not_a_candidate"]
    assert "masked out" in "\n".join(summary_lines(part))
    train = load_split(tmp_path, "train")
    for s in train:
        ok = s["status"] == LABELLED
        assert (s["label"][ok] >= 0).all() and (s["label"][~ok] == -1).all()
        b, i = np.nonzero(ok)
        assert s["candidate_mask"][b, i, s["label"][b, i]].all()


def test_rollout_part_is_added_beside_the_initial_one(tmp_path):
    generate(DatagenConfig(samples=20, shard_size=20, team_size=4), tmp_path)
    part = generate(DatagenConfig(samples=30, shard_size=15, team_size=4,
                                  rollout_policy="random", round=1, record_every=10), tmp_path)
    assert part["totals"]["samples"] == 30
    assert set(read_manifest(tmp_path)["parts"]) == {"initial-n4", "rollout1-n4"}
    states = load_split(tmp_path, "train")
    assert sum(len(s["split"]) for s in states) == 12 + 18


def test_other_settings_in_the_same_folder_are_refused(tmp_path):
    generate(DatagenConfig(samples=10, shard_size=10, team_size=3), tmp_path)
    with pytest.raises(PerimeterDefenseError, match="other settings"):
        generate(DatagenConfig(samples=20, shard_size=10, team_size=3), tmp_path)


def test_corrupt_shard_is_detected(tmp_path):
    generate(DatagenConfig(samples=10, shard_size=10, team_size=3), tmp_path)
    path = tmp_path / "initial-n3-00000.npz"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(PerimeterDefenseError, match="checksum"):
        load_split(tmp_path, "train")
    with pytest.raises(PerimeterDefenseError, match="no manifest.json"):
        load_split(tmp_path / "nothing", "train")


def test_bad_config_is_an_error():
    with pytest.raises(PerimeterDefenseError):
        DatagenConfig(samples=0)
    with pytest.raises(PerimeterDefenseError):
        DatagenConfig(scenario="moon")
    with pytest.raises(PerimeterDefenseError):
        DatagenConfig(round=2)
