import csv

import pytest
import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.checkpoint import export_checkpoint, load_checkpoint
from perimeter_defense.learn.datagen import DatagenConfig, generate
from perimeter_defense.learn.training import TrainConfig, train


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    generate(DatagenConfig(samples=120, shard_size=60, team_size=5), folder)
    generate(DatagenConfig(samples=40, shard_size=40, team_size=8), folder)  # a second size
    return folder


def test_training_logs_and_checkpoints(dataset, tmp_path):
    result = train(dataset, tmp_path / "run", TrainConfig(epochs=2, batch_size=16))
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert all(0 <= float(r["val_accuracy"]) <= 1 for r in rows)
    assert float(rows[1]["lr"]) < float(rows[0]["lr"])  # cosine schedule
    model, meta = load_checkpoint(result["best"])
    assert meta["model_config"]["kind"] == "gnn" and meta["team_sizes"] == [5, 8]
    raw = torch.load(result["last"], weights_only=True)
    assert raw["train_config"]["beta1"] == 0.5


def test_resume_of_a_finished_run_changes_nothing(dataset, tmp_path):
    config = TrainConfig(model="mlp-paper", epochs=2, batch_size=16, seed=4)
    first = train(dataset, tmp_path / "run", config)
    before = torch.load(tmp_path / "run" / "last.pt", weights_only=True)["state_dict"]
    again = train(dataset, tmp_path / "run", config, resume=True)
    after = torch.load(tmp_path / "run" / "last.pt", weights_only=True)["state_dict"]
    assert again["metrics"] == first["metrics"]
    for key in before:
        torch.testing.assert_close(before[key], after[key])


def test_resume_from_a_middle_epoch_matches_an_uninterrupted_run(dataset, tmp_path):
    config = TrainConfig(epochs=3, batch_size=16, seed=2)
    train(dataset, tmp_path / "full", config)

    class Stop(Exception):
        pass

    import perimeter_defense.learn.training as training

    original = training._write_metrics
    calls = []

    def stop_after_two(path, metrics):
        original(path, metrics)
        calls.append(len(metrics))
        if len(metrics) == 2:
            raise Stop

    training._write_metrics = stop_after_two
    try:
        with pytest.raises(Stop):
            train(dataset, tmp_path / "cut", config)
    finally:
        training._write_metrics = original
    assert torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["epoch"] == 2
    result = train(dataset, tmp_path / "cut", config, resume=True)
    assert [m["epoch"] for m in result["metrics"]] == [1, 2, 3]
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["state_dict"]
    for key in a:
        torch.testing.assert_close(a[key], b[key])


def test_resume_needs_the_same_recipe(dataset, tmp_path):
    train(dataset, tmp_path / "run", TrainConfig(epochs=1, batch_size=16))
    with pytest.raises(PerimeterDefenseError, match="trained with"):
        train(dataset, tmp_path / "run", TrainConfig(epochs=1, batch_size=32), resume=True)
    with pytest.raises(PerimeterDefenseError, match="does not exist"):
        train(dataset, tmp_path / "other", TrainConfig(epochs=1), resume=True)


def test_corrupt_or_mismatched_checkpoint_is_a_clear_error(dataset, tmp_path):
    result = train(dataset, tmp_path / "run", TrainConfig(epochs=1, batch_size=16))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(open(result["best"], "rb").read()[:200])
    with pytest.raises(PerimeterDefenseError, match="corrupt"):
        load_checkpoint(bad)
    data = torch.load(result["best"], weights_only=True)
    data["model_config"]["hops"] = 1  # weights no longer fit
    torch.save(data, tmp_path / "mismatch.pt")
    with pytest.raises(PerimeterDefenseError, match="does not match"):
        load_checkpoint(tmp_path / "mismatch.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(PerimeterDefenseError, match="not a perimeter-defense checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(PerimeterDefenseError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    export_checkpoint(result["last"], tmp_path / "small.pt")
    small = torch.load(tmp_path / "small.pt", weights_only=True)
    assert "optimizer" not in small
    load_checkpoint(tmp_path / "small.pt")


def test_bad_recipe_is_an_error():
    with pytest.raises(PerimeterDefenseError):
        TrainConfig(model="transformer")
    with pytest.raises(PerimeterDefenseError):
        TrainConfig(epochs=0)


def test_resume_from_weights_only_is_one_line(dataset, tmp_path):
    """best.pt copied over last.pt: no optimizer state to resume from."""
    import shutil

    config = TrainConfig(model="mlp-paper", epochs=1, batch_size=16)
    result = train(dataset, tmp_path / "run", config)
    shutil.copyfile(result["best"], tmp_path / "run" / "last.pt")
    with pytest.raises(PerimeterDefenseError, match="holds weights only"):
        train(dataset, tmp_path / "run", config, resume=True)


def test_a_second_training_into_the_same_run_folder_is_refused(dataset, tmp_path):
    from perimeter_defense.io import exclusive_lock

    with exclusive_lock(tmp_path / "run" / ".train.lock", "test"):
        with pytest.raises(PerimeterDefenseError, match="in use by another running command"):
            train(dataset, tmp_path / "run", TrainConfig(epochs=1))


def test_a_dataset_too_small_to_split_is_one_line(tmp_path):
    folder = tmp_path / "tiny"
    generate(DatagenConfig(samples=3, shard_size=3, team_size=3), folder)
    with pytest.raises(PerimeterDefenseError, match="no (train|val) states"):
        train(folder, tmp_path / "run", TrainConfig(epochs=1))
    assert not (tmp_path / "run").exists()


def test_another_runs_folder_is_refused_before_any_work_unless_overwritten(dataset, tmp_path):
    run = tmp_path / "run"
    train(dataset, run, TrainConfig(epochs=1, batch_size=16))
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    other = TrainConfig(epochs=2, batch_size=16)
    with pytest.raises(
        PerimeterDefenseError,
        match=r"holds best.pt, config.json, last.pt, metrics.csv of a training run with other"
        r" settings \(train_config.epochs\); .*--overwrite",
    ):
        train(dataset, run, other)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    with pytest.raises(PerimeterDefenseError, match="exclude each other"):
        train(dataset, run, other, resume=True, overwrite=True)
    result = train(dataset, run, other, overwrite=True)
    assert [m["epoch"] for m in result["metrics"]] == [1, 2]
    again = train(dataset, run, other)  # the same settings: trained again, as before
    assert [m["val_accuracy"] for m in again["metrics"]] == [
        m["val_accuracy"] for m in result["metrics"]
    ]
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "config.json").write_text('{"evaluation": {}, "run": {}}')
    with pytest.raises(PerimeterDefenseError, match="config.json of another kind of run"):
        train(dataset, sweep, other)


def test_train_refuses_to_export_onto_a_file_of_its_run(dataset, tmp_path, capsys):
    from perimeter_defense.cli import main

    (tmp_path / "run").mkdir()
    argv = ["train", "--data", str(dataset), "--out", str(tmp_path / "run"), "--epochs", "1"]
    assert main([*argv, "--export", str(tmp_path / "run" / "last.pt")]) == 2
    err = capsys.readouterr().err
    assert "is last.pt of the run folder" in err and err.count("\n") == 1
    assert list((tmp_path / "run").iterdir()) == []
