"""Kill the long commands at random moments and resume them: the outputs equal an uninterrupted
run of the same command.

Each test runs the command as a subprocess in its own session and kills the whole process group
(the command and its workers) with SIGKILL, :data:`KILLS` times at delays drawn from a seeded
generator, each restart resuming the same output folder; then it lets the command finish. A kill
waits until the restarted command has written something new (a shard, an epoch, a row) and then
lands after a random extra delay of up to a fraction of the uninterrupted run's time, so most
kills cut work in the middle; at least one per command must find the work unfinished.

The fast tests below replay, in this process, the states such a kill leaves behind.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from perimeter_defense.cli import main
from perimeter_defense.experiments import evaluation as ev
from perimeter_defense.experiments import results
from perimeter_defense.learn.datagen import DatagenConfig, generate
from perimeter_defense.learn.shards import MANIFEST
from perimeter_defense.learn.training import TrainConfig, train

KILLS = 3
#: Seed of the kill delays.
SEED = 2024
#: One torch thread: the toy networks gain nothing from a second one on two busy cores.
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "perimeter_defense.cli", *args]


def _timed_reference(argv: list[str]) -> float:
    """Run ``argv`` uninterrupted in this process; returns its seconds."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the subprocesses under ENV
    try:
        start = time.perf_counter()
        assert main(argv) == 0
        return time.perf_counter() - start
    finally:
        torch.set_num_threads(threads)


def _kill_and_resume(
    argv: Callable[[], list[str]],
    progress: Callable[[], int],
    finished: Callable[[], bool],
    spread: float,
    rng: np.random.Generator,
    record_property: Callable[[str, object], None],
) -> None:
    """Start, kill after new progress plus a random delay, :data:`KILLS` times; then finish."""
    kills = interrupted = 0
    for _ in range(KILLS):
        before = progress()
        # stderr to a file, not a pipe: a killed command must never block on a full pipe
        with tempfile.TemporaryFile("w+") as err:
            proc = subprocess.Popen(
                argv(), stdout=subprocess.DEVNULL, stderr=err, env=ENV, start_new_session=True
            )
            _kill_after_progress(proc, progress, before, rng.uniform(0.0, spread))
            err.seek(0)
            message = err.read()
        if proc.returncode == -signal.SIGKILL:
            kills += 1
            interrupted += not finished()
        else:  # it finished before the kill landed: fine, the rest resumes nothing
            assert proc.returncode == 0, message
    record_property("kills", kills)
    record_property("kills_that_interrupted_work", interrupted)
    assert interrupted >= 1, f"none of {kills} kills found unfinished work"
    done = subprocess.run(argv(), capture_output=True, text=True, env=ENV, timeout=120)
    assert done.returncode == 0, done.stderr
    assert finished()


def _kill_after_progress(
    proc: subprocess.Popen, progress: Callable[[], int], before: int, delay: float
) -> None:
    """Wait until ``progress()`` passes ``before`` (or the command ends), then ``delay`` more
    seconds, then SIGKILL the command's process group (the command and its workers)."""
    deadline = time.monotonic() + 60
    try:
        while proc.poll() is None and progress() <= before and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(delay)
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def _manifest_shards(folder: Path) -> int:
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return 0
    return sum(len(part["shards"]) for part in manifest["parts"].values())


@pytest.mark.slow
def test_killed_generate_resumes_to_the_same_shards(tmp_path, record_property):
    args = [
        "generate",
        "--samples",
        "3200",
        "--shard-size",
        "200",
        "--team-size",
        "20",
        "--seed",
        "3",
        "--workers",
        "2",
        "--no-progress",
    ]
    full, cut = tmp_path / "full", tmp_path / "cut"
    seconds = _timed_reference([*args, "--out", str(full)])
    manifest = json.loads((full / MANIFEST).read_text())
    n_shards = len(manifest["parts"]["initial-n20"]["shards"])
    assert n_shards == 16

    _kill_and_resume(
        lambda: _command(*args, "--out", str(cut)),
        progress=lambda: _manifest_shards(cut),
        finished=lambda: _manifest_shards(cut) == n_shards,
        spread=seconds / (3 * KILLS),
        rng=np.random.default_rng(SEED),
        record_property=record_property,
    )

    assert json.loads((cut / MANIFEST).read_text()) == manifest
    assert sorted(p.name for p in cut.iterdir()) == sorted(p.name for p in full.iterdir())
    assert _temporaries(cut) == []
    for path in full.glob("*.npz"):
        assert (cut / path.name).read_bytes() == path.read_bytes(), path.name


def _metric_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def _epochs_logged(run: Path) -> int:
    try:
        return max(len((run / "metrics.csv").read_text().splitlines()) - 1, 0)
    except FileNotFoundError:
        return 0


def _epochs_saved(run: Path) -> int:
    if not (run / "last.pt").exists():
        return 0
    return int(torch.load(run / "last.pt", weights_only=True)["epoch"])


@pytest.mark.slow
def test_killed_train_resumes_to_the_same_weights_and_metrics(tmp_path, record_property):
    data = tmp_path / "data"
    generate(DatagenConfig(samples=600, shard_size=300, team_size=4, seed=1), data, workers=2)
    epochs = 8
    args = [
        "train",
        "--data",
        str(data),
        "--epochs",
        str(epochs),
        "--batch-size",
        "8",
        "--hops",
        "2",
        "--seed",
        "5",
        "--no-progress",
    ]
    full, cut = tmp_path / "full", tmp_path / "cut"
    seconds = _timed_reference([*args, "--out", str(full)])

    def argv() -> list[str]:  # the user's rerun: --resume once there is a last.pt to resume
        resume = ["--resume"] if (cut / "last.pt").exists() else []
        return _command(*args, "--out", str(cut), *resume)

    _kill_and_resume(
        argv,
        progress=lambda: _epochs_logged(cut),
        finished=lambda: _epochs_saved(cut) == epochs,
        spread=seconds / (3 * KILLS),
        rng=np.random.default_rng(SEED + 1),
        record_property=record_property,
    )

    assert _metric_rows(cut / "metrics.csv") == _metric_rows(full / "metrics.csv")
    assert len(_metric_rows(cut / "metrics.csv")) == epochs
    for name in ("last.pt", "best.pt"):
        a = torch.load(full / name, weights_only=True)
        b = torch.load(cut / name, weights_only=True)
        assert a["epoch"] == b["epoch"]
        assert a["state_dict"].keys() == b["state_dict"].keys()
        for key in a["state_dict"]:
            assert torch.equal(a["state_dict"][key], b["state_dict"][key]), (name, key)
    assert _temporaries(cut) == []


def _log_keys(path: Path) -> list[str]:
    """Keys of the complete lines of a results log (a torn last line is left out)."""
    try:
        lines = path.read_text().split("\n")[:-1]
    except FileNotFoundError:
        return []
    return [json.loads(line)["key"] for line in lines if line.strip()]


@pytest.mark.slow
def test_killed_evaluate_resumes_to_every_cell_exactly_once(tmp_path, record_property):
    args = [
        "evaluate",
        "--policies",
        "expert,greedy,random",
        "--sizes",
        "2,4,6",
        "--trials",
        "2",
        "--seed",
        "7",
        "--workers",
        "2",
        "--no-progress",
    ]
    full, cut = tmp_path / "full", tmp_path / "cut"
    seconds = _timed_reference([*args, "--out", str(full)])
    cells = ev.make_cells(
        ev.EvaluationConfig.make(
            policies=("expert", "greedy", "random"), sizes=(2, 4, 6), trials=2, seed=7
        )
    )
    log = cut / results.RESULTS_LOG

    _kill_and_resume(
        lambda: _command(*args, "--out", str(cut)),
        progress=lambda: len(_log_keys(log)),
        finished=lambda: len(set(_log_keys(log))) == len(cells),
        spread=seconds / (3 * KILLS),
        rng=np.random.default_rng(SEED + 2),
        record_property=record_property,
    )

    keys = _log_keys(log)
    assert len(keys) == len(set(keys)) == len(cells)
    assert set(keys) == {cell.key for cell in cells}
    resumed = results.load_rows(cut / results.RESULTS_JSON)
    reference = results.load_rows(full / results.RESULTS_JSON)
    assert [results.comparable(r) for r in resumed] == [results.comparable(r) for r in reference]
    assert _temporaries(cut) == []


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    generate(DatagenConfig(samples=60, shard_size=60, team_size=4), folder)
    return folder


def test_a_kill_between_last_pt_and_metrics_csv_is_repaired_on_resume(small_dataset, tmp_path):
    config = TrainConfig(model="mlp-paper", epochs=2, batch_size=16, seed=1)
    run = tmp_path / "run"
    train(small_dataset, run, config)
    after_full = torch.get_rng_state()
    complete = (run / "metrics.csv").read_text()
    # the last epoch's checkpoint was saved, its metrics row and the temporaries were not
    (run / "metrics.csv").write_text("".join(complete.splitlines(keepends=True)[:-1]))
    (run / ".metrics.csv.u7r2ka_1.tmp").write_text("epoch,")
    (run / ".best.pt.q0q0q0q0.tmp").write_bytes(b"\0")
    torch.manual_seed(99)  # whatever the caller did meanwhile
    train(small_dataset, run, config, resume=True)
    assert (run / "metrics.csv").read_text() == complete
    assert _temporaries(run) == []
    # the global torch generator continues from the checkpoint, as in the uninterrupted run
    assert torch.equal(torch.get_rng_state(), after_full)


def test_evaluate_removes_the_temporaries_of_a_killed_run(tmp_path):
    (tmp_path / ".results.json.abcd_123.tmp").write_text("[")
    (tmp_path / ".config.json.abcd_123.tmp").write_text("{")
    (tmp_path / ".notes.txt.abcd_123.tmp").write_text("someone else's")
    config = ev.EvaluationConfig.make(policies=("greedy",), sizes=(2,), trials=1)
    ev.evaluate(config, tmp_path, workers=1, progress=False)
    assert _temporaries(tmp_path) == [".notes.txt.abcd_123.tmp"]
