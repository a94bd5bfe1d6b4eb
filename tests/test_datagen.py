import json
import sys

import numpy as np
import pytest

from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.datagen import DatagenConfig, generate, make_shard, summary_lines
from perimeter_defense.learn.features import LABELLED
from perimeter_defense.learn.shards import MANIFEST, load_split, read_manifest


def _digests(folder):
    m = read_manifest(folder)
    return {
        name: {k: v["sha256"] for k, v in part["shards"].items()}
        for name, part in m["parts"].items()
    }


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
    part = generate(
        DatagenConfig(
            samples=30,
            shard_size=15,
            team_size=4,
            rollout_policy="random",
            round=1,
            record_every=10,
        ),
        tmp_path,
    )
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
    with pytest.raises(PerimeterDefenseError, match="does not exist"):
        load_split(tmp_path / "nothing", "train")
    (tmp_path / "empty").mkdir()
    with pytest.raises(PerimeterDefenseError, match="no manifest.json"):
        load_split(tmp_path / "empty", "train")


def test_bad_config_is_an_error():
    with pytest.raises(PerimeterDefenseError):
        DatagenConfig(samples=0)
    with pytest.raises(PerimeterDefenseError):
        DatagenConfig.make(scenario="moon")
    with pytest.raises(PerimeterDefenseError):
        DatagenConfig(round=2)


def test_temporaries_left_by_a_killed_run_are_removed(tmp_path):
    config = DatagenConfig(samples=20, shard_size=10, team_size=3)
    tmp_path.joinpath(".initial-n3-00001.npz.k2j4_x9q.tmp").write_bytes(b"half a shard")
    tmp_path.joinpath(".manifest.json.0abc1234.tmp").write_text("{")
    tmp_path.joinpath(".results.csv.0abc1234.tmp").write_text("another command's")
    generate(config, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")) == [
        ".results.csv.0abc1234.tmp",
        "initial-n3-00000.npz",
        "initial-n3-00001.npz",
        MANIFEST,
    ]


def test_without_ray_the_error_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(PerimeterDefenseError, match=r'pip install "perimeter-defense\[ray\]"'):
        generate(DatagenConfig(samples=10, team_size=3), tmp_path / "d", backend="ray")
    assert not (tmp_path / "d").exists()


def test_address_needs_the_ray_backend(tmp_path, capsys):
    out = tmp_path / "d"
    code = main(
        [
            "generate",
            "--samples",
            "10",
            "--team-size",
            "3",
            "--out",
            str(out),
            "--address",
            "ray://nowhere:10001",
            "--no-progress",
        ]
    )
    assert code == 2
    assert "--backend ray" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_two_generate_runs_into_one_folder_keep_both_parts(tmp_path):
    """Concurrent writers of different parts: the manifest lists every shard of both."""
    import subprocess
    import sys

    def run(n: int) -> subprocess.Popen:
        argv = ["generate", "--samples", "800", "--shard-size", "40", "--team-size", str(n)]
        argv += ["--out", str(tmp_path), "--workers", "1", "--no-progress"]
        return subprocess.Popen(
            [sys.executable, "-m", "perimeter_defense.cli", *argv],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )

    procs = [run(6), run(7)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    parts = read_manifest(tmp_path)["parts"]
    assert sorted(parts) == ["initial-n6", "initial-n7"]
    assert all(len(parts[k]["shards"]) == 20 and parts[k]["complete"] for k in parts)


def test_a_second_writer_of_the_same_part_is_refused(tmp_path):
    from perimeter_defense.io import exclusive_lock

    config = DatagenConfig(samples=10, shard_size=10, team_size=3)
    with exclusive_lock(tmp_path / f".{config.part}.lock", "test"):
        with pytest.raises(PerimeterDefenseError, match="in use by another running command"):
            generate(config, tmp_path)


@pytest.mark.parametrize(
    "manifest",
    [
        {"format": "perimeter-defense-demonstrations/1"},
        {
            "format": "perimeter-defense-demonstrations/1",
            "parts": {"a": {"config": {}, "shards": "x"}},
        },
        {"format": "perimeter-defense-demonstrations/1", "parts": []},
    ],
)
def test_a_malformed_manifest_is_one_line(tmp_path, manifest):
    import json

    (tmp_path / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(PerimeterDefenseError, match="parts|part"):
        read_manifest(tmp_path)


def test_a_team_too_large_to_label_is_refused_before_any_work():
    with pytest.raises(PerimeterDefenseError, match="team_size must be at most 5000"):
        DatagenConfig(samples=10, team_size=20_000)


def test_a_shard_holds_exactly_the_members_the_reader_accepts(tmp_path):
    from perimeter_defense.learn.shards import SHARD_MEMBERS

    generate(DatagenConfig(samples=10, shard_size=10, team_size=3), tmp_path)
    (shard,) = tmp_path.glob("*.npz")
    with np.load(shard) as arrays:
        assert sorted(arrays.files) == sorted(SHARD_MEMBERS)
