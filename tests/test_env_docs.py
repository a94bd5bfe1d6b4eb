"""Every Python block of ``docs/environments.md`` runs as written, at the tiny size its
``# tests:`` comment gives, with no adapter code."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).parents[1] / "docs" / "environments.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
SIZE = re.compile(r"^(?P<lhs>[\w, ]+) = .+?  # tests: (?P<tiny>.+)$", flags=re.M)
NEEDS = {
    "PettingZoo": ("pettingzoo",),
    "Collector": ("torchrl",),
    "VideoRecorder": ("torchrl",),
    "BenchMARL": ("benchmarl",),
    "SuperSuit": ("supersuit", "stable_baselines3"),
}


def _name(block: str) -> str:
    for name in ("VideoRecorder", "Collector", "benchmarl", "supersuit", "parallel_env"):
        if name in block:
            return {"benchmarl": "BenchMARL", "supersuit": "SuperSuit"}.get(
                name, "PettingZoo" if name == "parallel_env" else name
            )
    raise AssertionError(f"unrecognised block:\n{block}")


def test_the_doc_has_the_four_stacks():
    assert {_name(b) for b in BLOCKS} == set(NEEDS)


# BenchMARL builds its experiment and evaluates; SB3 trains a rollout: tens of seconds
SLOW = {"BenchMARL", "SuperSuit"}


@pytest.mark.parametrize(
    "block",
    [pytest.param(b, marks=pytest.mark.slow) if _name(b) in SLOW else b for b in BLOCKS],
    ids=[_name(b) for b in BLOCKS],
)
def test_doc_block_runs_at_tiny_size(block, tmp_path, monkeypatch):
    for module in NEEDS[_name(block)]:
        pytest.importorskip(module)
    tiny, count = SIZE.subn(lambda m: f"{m['lhs']} = {m['tiny']}", block)
    assert count == 1, "each block names its size once, with a `# tests:` value"
    monkeypatch.chdir(tmp_path)
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    try:
        exec(compile(tiny, f"{DOC.name}:{_name(block)}", "exec"), {"__name__": "__doc__"})
    finally:
        torch.set_num_threads(threads)
