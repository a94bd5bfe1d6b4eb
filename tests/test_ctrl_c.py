"""Ctrl-C at any moment, imports included, ends a command with one line and exit code 130.

The delay counts from the moment the console script has installed its guard (it creates the
file named by ``PERIMETER_DEFENSE_READY_FILE``): a signal inside the interpreter's own start-up,
before any of the package runs, cannot be caught by any program, and made the test flaky."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

SCRIPT = shutil.which("perimeter-defense") or str(
    __import__("pathlib").Path(sys.executable).with_name("perimeter-defense")
)


@pytest.mark.parametrize("delay", [0.0, 0.05, 0.3, 1.0, 2.5])
def test_ctrl_c_exits_130_without_a_traceback(delay, tmp_path):
    ready = tmp_path / "ready"
    proc = subprocess.Popen(
        [SCRIPT, "simulate", "--team-size", "60", "--games", "8", "--policy", "gnn"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PERIMETER_DEFENSE_READY_FILE": str(ready)},
    )
    deadline = time.monotonic() + 60
    while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert ready.exists(), "the console script never installed its guard"
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the command finished before the signal")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.count("\n") <= 1, err
