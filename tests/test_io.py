"""File input and output: atomic writes with ordinary permissions that no crash leaves half
done, logs never written through links, bounded reads of regular files and archives."""

from __future__ import annotations

import errno
import io
import os
import signal
import stat
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import append_durably, atomic_path, atomic_write_text
from perimeter_defense.reading import read_input_bytes, read_npz, shorten


def test_write_replaces_in_one_step(tmp_path):
    path = tmp_path / "out.txt"
    atomic_write_text(path, "first")
    atomic_write_text(path, "second")
    assert path.read_text() == "second"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_a_failed_write_leaves_nothing_behind(tmp_path):
    path = tmp_path / "out.txt"
    atomic_write_text(path, "kept")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash")
    assert path.read_text() == "kept"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_files_get_the_permissions_of_a_plain_open(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic_write_text(tmp_path / "atomic.txt", "x")
    mode = stat.S_IMODE(os.stat(tmp_path / "atomic.txt").st_mode)
    assert mode == stat.S_IMODE(os.stat(plain).st_mode)


def test_a_killed_writer_leaves_a_temporary_that_the_next_write_removes(tmp_path):
    target = tmp_path / "out.t.npz"
    code = (
        "import os, signal, sys\n"
        "from perimeter_defense.io import atomic_path\n"
        "with atomic_path(sys.argv[1]) as tmp:\n"
        "    tmp.write_bytes(b'x' * 1000)\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(target)], timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    (tmp_path / "other.txt").write_text("kept")
    atomic_write_text(target, "done")
    assert sorted(os.listdir(tmp_path)) == ["other.txt", "out.t.npz"]


def test_a_live_writers_temporary_is_left_alone(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_path(target) as mine:
        mine.write_text("in progress")
        atomic_write_text(target, "other writer")
        assert mine.exists()
    assert target.read_text() == "in progress"


def test_a_full_disk_names_the_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left") as caught:
        atomic_write_text(tmp_path / "out.txt", "x")
    assert caught.value.filename == str(tmp_path / "out.txt")
    assert os.listdir(tmp_path) == []


def test_logs_are_never_written_through_a_symbolic_link(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("kept\n")
    (tmp_path / "log.jsonl").symlink_to(victim)
    with pytest.raises(PerimeterDefenseError, match="symbolic link"):
        append_durably(tmp_path / "log.jsonl", "results log", "line\n")
    assert victim.read_text() == "kept\n"


def test_a_fifo_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "p.json")
    with pytest.raises(PerimeterDefenseError, match="not a regular file"):
        read_input_bytes(tmp_path / "p.json", "input")


def _npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def test_an_archive_bomb_is_refused_from_its_headers(tmp_path):
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        with archive.open("a.npy", "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(300):
                f.write(chunk)
    assert path.stat().st_size < 4 << 20
    with pytest.raises(PerimeterDefenseError, match="would decompress to over"):
        read_npz(path, "trajectory file")


def test_a_npy_header_declaring_a_huge_array_is_refused_before_allocating(tmp_path):
    data = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        data, {"descr": "<f8", "fortran_order": False, "shape": (200_000, 1_000_000)}
    )
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("a.npy", data.getvalue() + bytes(64))
    with pytest.raises(PerimeterDefenseError, match="refused before allocating"):
        read_npz(path, "trajectory file")


def test_npz_reading_refuses_pickles_and_other_compressions(tmp_path):
    path = tmp_path / "objects.npz"
    np.savez(path, a=np.array([{"x": 1}], dtype=object))
    with pytest.raises(PerimeterDefenseError, match="Python objects"):
        read_npz(path, "trajectory file")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_BZIP2) as archive:
        archive.writestr("a.npy", b"x")
    with pytest.raises(PerimeterDefenseError, match="compression method"):
        read_npz(path, "trajectory file")


def test_npz_round_trip(tmp_path):
    path = tmp_path / "ok.npz"
    path.write_bytes(_npz_bytes(a=np.arange(5), b=np.ones((2, 3))))
    arrays = read_npz(path, "trajectory file")
    assert arrays["a"].tolist() == [0, 1, 2, 3, 4] and arrays["b"].shape == (2, 3)


def test_long_values_are_cut_in_messages():
    assert shorten("x" * 10_000_000) == "x" * 79 + "…"
    assert shorten("short") == "short"


def test_inputs_over_their_size_limit_are_refused(tmp_path):
    (tmp_path / "big.json").write_bytes(bytes(20))
    with pytest.raises(PerimeterDefenseError, match="is 20 bytes; the limit is 10"):
        read_input_bytes(tmp_path / "big.json", "input", limit=10)


def test_messages_are_bounded():
    from perimeter_defense.cli.arguments import user_message

    assert len(user_message("bad value '" + "y" * 5000 + "' " + "z " * 1000)) <= 600


def test_a_refused_run_never_deletes_the_holders_lock(tmp_path):
    """A run refused because another holds the folder leaves the holder's lock in place, so
    a third run is refused too (the lock cannot be bypassed)."""
    from perimeter_defense.io import run_folder_lock

    folder = tmp_path / "run"
    with run_folder_lock(folder, ".x.lock"):
        inode = (folder / ".x.lock").stat().st_ino
        for _ in range(2):
            with pytest.raises(PerimeterDefenseError, match="in use"):
                with run_folder_lock(folder, ".x.lock"):
                    pass
        assert (folder / ".x.lock").stat().st_ino == inode


def test_a_run_refused_inside_its_fresh_folder_leaves_none(tmp_path):
    from perimeter_defense.io import run_folder_lock

    folder = tmp_path / "run"
    with pytest.raises(PerimeterDefenseError, match="bad recipe"):
        with run_folder_lock(folder, ".x.lock"):
            raise PerimeterDefenseError("bad recipe")
    assert not folder.exists()


@pytest.mark.parametrize("kind", ["exclusive", "waiting"])
def test_a_symlinked_lock_is_refused_and_never_followed(tmp_path, kind):
    from perimeter_defense.io import exclusive_lock, waiting_lock

    target = tmp_path / "outside"
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / ".x.lock").symlink_to(target)
    lock = (
        exclusive_lock(folder / ".x.lock", "run")
        if kind == "exclusive"
        else waiting_lock(folder / ".x.lock")
    )
    with pytest.raises(PerimeterDefenseError, match="symbolic link"):
        with lock:
            pass
    assert not target.exists()


def test_json_nested_too_deeply_is_a_one_line_refusal(tmp_path):
    from perimeter_defense.reading import read_json

    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(PerimeterDefenseError, match="nested too deeply"):
        read_json(path, "run record")
    path.write_text('{"a": ')
    with pytest.raises(PerimeterDefenseError, match="is not valid JSON"):
        read_json(path, "run record")


@pytest.mark.parametrize("command", ["dagger", "train"])
def test_a_deeply_nested_record_is_refused_by_the_cli(tmp_path, command):
    """A dagger ``config.json`` or a dataset ``manifest.json`` nested 100,000 deep is one line
    and exit 2, not a RecursionError."""
    deep = "[" * 100_000 + "]" * 100_000
    if command == "dagger":
        (tmp_path / "run").mkdir()
        (tmp_path / "run" / "config.json").write_text(deep)
        argv = ["dagger", "--out", str(tmp_path / "run"), "--rounds", "0", "--sizes", "3:1"]
    else:
        (tmp_path / "data").mkdir()
        (tmp_path / "data" / "manifest.json").write_text(deep)
        argv = ["train", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "run")]
    out = subprocess.run(
        [sys.executable, "-m", "perimeter_defense.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "nested too deeply" in out.stderr, out.stderr


def test_a_key_given_twice_is_refused_wherever_json_is_read(tmp_path):
    """``json`` keeps the last of a key given twice; every reader refuses it in one line
    naming the file and the key: records and manifests, config files, the results log."""
    from perimeter_defense.cli.config import read_table
    from perimeter_defense.experiments.results import ResultsLog
    from perimeter_defense.reading import read_json

    path = tmp_path / "config.json"
    path.write_text('{"trials": 3, "nested": {"seed": 1, "seed": 2}}')
    with pytest.raises(PerimeterDefenseError, match="'seed' is given twice") as info:
        read_json(path, "run record")
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    path.write_text('{"seed": 1, "team-size": 4, "seed": 2}')
    with pytest.raises(PerimeterDefenseError, match=r"--config .*'seed' is given twice"):
        read_table(str(path))
    log = tmp_path / "results.jsonl"
    log.write_text('{"key": "a", "row": {}, "key": "b"}\n')
    with pytest.raises(PerimeterDefenseError, match="line 1: the key 'key' is given twice"):
        ResultsLog(log, repair=False)
