"""``manifest.json`` of a DAgger run: what made its files.

Every invocation of the run is listed with its command line, the commit of the code, the
versions of Python, PyTorch and NumPy, and the CPU seconds it spent per round; every round with
its game seeds, state counts and record intervals. It is the one file of a run folder (with
``log.txt``) that differs between two runs of one recipe: the rest are byte-identical.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_write_text
from perimeter_defense.learn.dagger_config import DaggerConfig
from perimeter_defense.reading import read_json

MANIFEST_FILE = "manifest.json"


class RunManifest:
    """``manifest.json``: what made the run's files. Every invocation of the run is listed
    with its command, the commit of the code and the CPU seconds it spent per round; the
    rounds with their game seeds and state counts."""

    def __init__(self, path: Path, config: DaggerConfig, command: str | None) -> None:
        import platform
        import sys

        self.path = path
        old: dict = {}
        if path.is_file() and not path.is_symlink():
            with contextlib.suppress(PerimeterDefenseError, ValueError):
                loaded = read_json(path, "run manifest")
                old = loaded if isinstance(loaded, dict) else {}
        runs = old.get("invocations")
        rounds = old.get("rounds")
        self.runs: list[Any] = runs if isinstance(runs, list) else []
        self.rounds: dict[str, Any] = rounds if isinstance(rounds, dict) else {}
        self.data: dict[str, Any] = {
            "format": "perimeter-defense/dagger-manifest-v1",
            "recipe": config.to_json(),
            "rounds": self.rounds,
            "invocations": self.runs,
        }
        self.config = config
        self.cpu: dict[str, float] = {}
        self.invocation: dict[str, Any] = {
            "command": command,
            "commit": code_commit(),
            "python": platform.python_version(),
            "torch": _torch_version(),
            "numpy": np.__version__,
            "platform": sys.platform,
            "cpu_seconds": self.cpu,
        }
        self.runs.append(self.invocation)

    def round_done(self, r: int, states: dict, cpu0: float) -> None:
        self.cpu[str(r)] = round(time.process_time() - cpu0, 1)
        self.rounds[str(r)] = {
            str(g.key): {
                "games": g.games,
                "first_seed": self.config.game_seed(r, g.key),
                "states": int(states.get(g.key, 0)),
                "record_every": g.every,
            }
            for g in self.config.groups()
        }
        atomic_write_text(self.path, json.dumps(self.data, indent=1, sort_keys=True) + "\n")


def code_commit() -> str | None:
    """The git commit of the code, when it runs from a checkout (None otherwise)."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"],
        cwd=here,
        capture_output=True,
        text=True,
        timeout=10,
    )
    return out.stdout.strip() + ("+modified" if dirty.stdout.strip() else "")


def _torch_version() -> str:
    import torch

    return str(torch.__version__)
