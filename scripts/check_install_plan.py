"""Check that installing an extra keeps the user's PyTorch: ask pip for its plan, change nothing.

    python scripts/check_install_plan.py EXTRA [PIN ...]

runs ``pip install --dry-run --report`` for ``-e ".[EXTRA]" PIN ...`` in the running
interpreter's environment and fails (exit 1) if the plan would install or replace ``torch``
or pull any CUDA package (``nvidia-*``, ``cuda-*``, ``triton``). ``make check-install-plan``
runs it for the ``benchmarl`` extra on top of ``.[rl]``, the order the documentation gives.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Packages whose appearance in a plan means a GPU stack replaces the CPU one.
GPU_PREFIXES = ("nvidia-", "cuda-", "triton")


def planned(extra: str, pins: list[str]) -> list[tuple[str, str]]:
    """(name, version) of every package pip would install for ``-e ".[extra]" pins``."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "plan.json"
        env = dict(os.environ, PIP_CONSTRAINT="")  # the user's resolver, no machine caps
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "install",
                "--dry-run",
                "--quiet",
                "--report",
                str(report),
                "-e",
                f"{ROOT}[{extra}]",
                *pins,
            ],
            check=True,
            env=env,
        )
        data = json.loads(report.read_text())
    return [(i["metadata"]["name"], i["metadata"]["version"]) for i in data["install"]]


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: check_install_plan.py EXTRA [PIN ...]", file=sys.stderr)
        return 2
    plan = planned(argv[0], argv[1:])
    bad = [(n, v) for n, v in plan if n.lower() == "torch" or n.lower().startswith(GPU_PREFIXES)]
    names = ", ".join(f"{n} {v}" for n, v in plan) or "nothing"
    print(f"pip would install: {names}")
    if bad:
        print("the plan replaces torch or pulls CUDA: " + ", ".join(f"{n} {v}" for n, v in bad))
        return 1
    print("torch kept, no CUDA package")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
