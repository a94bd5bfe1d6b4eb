"""What ``train`` accepts as a dataset: finished parts, shards inside their folder, arrays that
agree with their part; and the names of the networks it fits."""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from perimeter_defense import cli  # noqa: E402
from perimeter_defense.errors import PerimeterDefenseError  # noqa: E402
from perimeter_defense.learn.datagen import DatagenConfig, generate  # noqa: E402
from perimeter_defense.learn.shards import MANIFEST, load_split, read_manifest  # noqa: E402
from perimeter_defense.learn.training import TrainConfig, train  # noqa: E402

SHARD = "initial-n4-00000.npz"


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("data")
    generate(DatagenConfig(samples=20, shard_size=10, team_size=4), folder)
    return folder


@pytest.fixture
def dataset(source, tmp_path) -> Path:
    folder = tmp_path / "data"
    shutil.copytree(source, folder)
    return folder


def edit_manifest(folder: Path, change) -> None:
    manifest = json.loads((folder / MANIFEST).read_text())
    change(manifest)
    (folder / MANIFEST).write_text(json.dumps(manifest))


def rewrite_shard(folder: Path, name: str, change) -> None:
    """Replace the arrays of shard ``name`` and update its checksum, as a forger would."""
    with np.load(folder / name) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    (folder / name).write_bytes(buffer.getvalue())
    digest = hashlib.sha256(buffer.getvalue()).hexdigest()

    def update(manifest):
        for part in manifest["parts"].values():
            for entry in part["shards"].values():
                if entry["file"] == name:
                    entry["sha256"] = digest

    edit_manifest(folder, update)


def run(capsys, *argv) -> tuple[int, str]:
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    if code == 2:
        assert len(lines) == 1 and "Traceback" not in err, err
    return code, err


class _deadline:
    """Fail instead of hanging: a read of ``/dev/zero`` or a FIFO must return at once."""

    def __enter__(self) -> None:
        def stop(signum, frame):
            raise TimeoutError("the dataset reader hung")

        self.previous = signal.signal(signal.SIGALRM, stop)
        signal.alarm(20)

    def __exit__(self, *exc) -> bool:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.previous)
        return False


def test_an_unfinished_part_is_refused_unless_asked_for(tmp_path, capsys):
    data = tmp_path / "data"
    generate(DatagenConfig(samples=20, shard_size=10, team_size=4), data, max_new_shards=1)
    assert read_manifest(data)["parts"]["initial-n4"]["complete"] is False
    with pytest.raises(PerimeterDefenseError, match="incomplete .*--allow-incomplete"):
        train(data, tmp_path / "run", TrainConfig(epochs=1, batch_size=4))
    assert not (tmp_path / "run").exists()
    code, err = run(capsys, "train", "--data", data, "--out", tmp_path / "r", "--no-progress")
    assert code == 2 and "1 of 2 shards" in err
    result = train(
        data, tmp_path / "run", TrainConfig(epochs=1, batch_size=4), allow_incomplete=True
    )
    assert result["train_samples"] == 6


def test_a_part_missing_a_shard_is_incomplete_even_without_the_flag(tmp_path):
    """A manifest edited to drop a shard and the ``complete`` flag is not trained on 2 of 3
    shards in silence."""
    import json

    data = tmp_path / "data"
    generate(DatagenConfig(samples=30, shard_size=10, team_size=4), data)
    manifest = json.loads((data / "manifest.json").read_text())
    part = manifest["parts"]["initial-n4"]
    del part["complete"]
    part["shards"].pop(sorted(part["shards"])[-1])
    (data / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(PerimeterDefenseError, match="2 of 3 shards"):
        train(data, tmp_path / "run", TrainConfig(epochs=1, batch_size=4))


@pytest.mark.parametrize(
    "file", ["../outside.npz", "/dev/zero", "sub/initial-n4-00000.npz", "..", "", "manifest.json"]
)
def test_a_shard_entry_outside_its_folder_is_refused(dataset, file):
    edit_manifest(dataset, lambda m: m["parts"]["initial-n4"]["shards"]["0"].update(file=file))
    with _deadline(), pytest.raises(PerimeterDefenseError, match="plain file name"):
        load_split(dataset, "train")


def test_a_shard_that_links_out_of_its_folder_is_refused(dataset, tmp_path):
    outside = tmp_path / "elsewhere.npz"
    shutil.move(dataset / SHARD, outside)
    os.symlink(outside, dataset / SHARD)
    with pytest.raises(PerimeterDefenseError, match="links outside"):
        load_split(dataset, "train")


def test_a_shard_that_is_a_device_does_not_hang(dataset):
    (dataset / SHARD).unlink()
    os.symlink("/dev/zero", dataset / SHARD)
    with _deadline(), pytest.raises(PerimeterDefenseError):
        load_split(dataset, "train")


def test_a_shard_of_another_team_size_is_refused(dataset, tmp_path):
    other = tmp_path / "five"
    generate(DatagenConfig(samples=10, shard_size=10, team_size=5), other)
    big = other / "initial-n5-00000.npz"
    rewrite_shard(dataset, SHARD, lambda a: a.update(np.load(big)))
    with pytest.raises(PerimeterDefenseError, match="team size 4"):
        load_split(dataset, "train")


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: a["intruders"].__setitem__((0, 0, 0, 2), np.nan), "NaN"),
        (lambda a: a["neighbours"].__setitem__((1, 0, 0, 0), np.inf), "NaN or infinite"),
        (lambda a: a["label"].__setitem__((0, 0), 99), "label"),
        (lambda a: a["label"].__setitem__((0, 0), -7), "label"),
        (lambda a: a["split"].__setitem__(0, 5), "split"),
        (lambda a: a.pop("candidate_mask"), "lacks"),
        (lambda a: a.update(label=a["label"].astype(np.float32)), "label"),
    ],
)
def test_a_shard_with_bad_values_is_refused_in_one_line(dataset, tmp_path, capsys, change, message):
    rewrite_shard(dataset, SHARD, change)
    with pytest.raises(PerimeterDefenseError, match=message):
        load_split(dataset, "train")
    code, _ = run(
        capsys, "train", "--data", dataset, "--out", tmp_path / "run", "--epochs", 1,
        "--no-progress",
    )  # fmt: skip
    assert code == 2 and not (tmp_path / "run").exists()


def test_a_missing_dataset_folder_is_named_as_missing(tmp_path, capsys):
    code, err = run(capsys, "train", "--data", tmp_path / "nonexistent", "--out", tmp_path / "r")
    assert code == 2 and "does not exist" in err and "empty" not in err


def test_generate_bounds_the_samples_with_a_reason(tmp_path, capsys):
    code, err = run(capsys, "generate", "--samples", 10**9, "--out", tmp_path / "d")
    assert code == 2 and "at most 10,000,000" in err and "memory" in err
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("name, flag", [("gnn", "dagger;"), ("mlp", "dagger --no-messages")])
def test_the_coordination_policies_names_are_refused_with_a_hint(tmp_path, capsys, name, flag):
    code, err = run(capsys, "train", "--data", tmp_path, "--out", tmp_path / "r", "--model", name)
    assert code == 2 and flag in err and "gnn-paper or mlp-paper" in err
    with pytest.raises(PerimeterDefenseError, match="perimeter-defense dagger"):
        TrainConfig(model=name)


def test_an_exported_gnn_paper_network_plays_as_gnn_paper_only(dataset, tmp_path, capsys):
    export = tmp_path / "x.pt"
    code, _ = run(
        capsys, "train", "--data", dataset, "--model", "gnn-paper", "--out", tmp_path / "run",
        "--epochs", 1, "--batch-size", 4, "--hops", 2, "--no-progress", "--export", export,
    )  # fmt: skip
    assert code == 0
    game = ["--team-size", 4, "--t-max", 0.3, "--no-progress", "--checkpoint", export]
    assert run(capsys, "simulate", "--policy", "gnn-paper", *game)[0] == 0
    code, err = run(capsys, "simulate", "--policy", "gnn", *game)
    assert code == 2 and "the policy gnn-paper takes it" in err


def test_a_shard_with_an_extra_member_is_refused_before_decompressing(tmp_path):
    import io
    import json
    import zipfile

    data = tmp_path / "data"
    generate(DatagenConfig(samples=10, shard_size=10, team_size=4), data)
    manifest = json.loads((data / "manifest.json").read_text())
    (entry,) = manifest["parts"]["initial-n4"]["shards"].values()
    shard = data / entry["file"]
    buffer = io.BytesIO(shard.read_bytes())
    with zipfile.ZipFile(buffer, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("zeros.npy", b"\0" * (8 << 20))
    shard.write_bytes(buffer.getvalue())
    with pytest.raises(PerimeterDefenseError, match="not one of its arrays"):
        load_split(data, "train", verify=False)


def test_a_shard_listed_twice_is_refused(tmp_path):
    import json

    data = tmp_path / "data"
    generate(DatagenConfig(samples=10, shard_size=10, team_size=4), data)
    manifest = json.loads((data / "manifest.json").read_text())
    shards = manifest["parts"]["initial-n4"]["shards"]
    (entry,) = shards.values()
    shards["again"] = dict(entry)
    (data / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(PerimeterDefenseError, match="twice"):
        load_split(data, "train", allow_incomplete=True)


def test_train_takes_every_seed_below_2_63_and_at_most_10000_epochs(dataset, tmp_path, capsys):
    """The largest seed every command accepts trains (its epoch generators reduced to 64
    bits, not PyTorch's overflow); a seed past it and ``--epochs 10000000`` are one line."""
    from perimeter_defense.sim.bounds import MAX_SEED

    out = tmp_path / "run"
    code, err = run(capsys, "train", "--data", dataset, "--out", out, "--epochs", 1,
                    "--batch-size", 4, "--seed", MAX_SEED, "--no-progress")  # fmt: skip
    assert code == 0, err
    with pytest.raises(PerimeterDefenseError, match=r"seed must lie in \[0, 2\*\*63\)"):
        TrainConfig(seed=MAX_SEED + 1)
    code, err = run(capsys, "train", "--data", dataset, "--out", tmp_path / "r2",
                    "--epochs", 10_000_000)  # fmt: skip
    assert code == 2 and "epochs must be at most 10,000; got 10000000" in err
    assert not (tmp_path / "r2").exists()


@pytest.mark.parametrize("value", [40.5, "40", True, 0, None])
def test_a_part_whose_counts_are_not_whole_numbers_is_refused(dataset, value):
    """``samples = 40.5`` in a part's config would leave its expected shard count unknown, and
    a part missing shards would pass as complete: the manifest is refused instead."""
    edit_manifest(dataset, lambda m: m["parts"]["initial-n4"]["config"].update(samples=value))
    with pytest.raises(PerimeterDefenseError, match="has samples = .* expected a positive"):
        load_split(dataset, "train")
    with pytest.raises(PerimeterDefenseError, match="samples must be an integer; got 40.5"):
        DatagenConfig(samples=40.5)
