"""The recipe of a fine-tune (:mod:`perimeter_defense.learn.finetune`), checked before
PyTorch is imported."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from perimeter_defense.errors import PerimeterDefenseError, check_number

#: Most iterations, games per scenario and scenarios of one run (a larger count is a typo).
MAX_ITERATIONS = 100_000
MAX_BATCH = 1024
MAX_TEAM = 1000


@dataclass(frozen=True)
class FinetuneConfig:
    """What a fine-tune runs; every field is the command-line option of the same name."""

    checkpoint: str = ""
    """The imitation network to start from (and to stay near)."""
    sizes: tuple[int, ...] = (10, 20, 40)
    """Team sizes played each iteration (N vs N)."""
    scenarios: int = 4
    """Scenarios per team size and iteration."""
    rollouts: int = 4
    """Games of each scenario, each with its own noise: the group its advantage is taken in."""
    iterations: int = 20
    """Iterations (one update each)."""
    lr: float = 3e-5
    """Adam's learning rate."""
    temperature: float = 0.25
    """Temperature of the sampled decisions (``gnn-sampled``'s by default)."""
    kl_weight: float = 0.1
    """Weight of ``KL(pi || pi_imitation)``."""
    replan_every: int = 10
    """Steps between two decisions (``gnn``'s 10 Hz)."""
    seed: int = 0
    """Seed of the scenarios, the noise and (``fresh``) the initial weights."""
    fresh: bool = False
    """Start from fresh weights of the checkpoint's architecture instead of its own: RL from
    scratch (set ``kl_weight`` to 0, or it pulls toward the checkpoint)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "sizes", tuple(self.sizes))
        if not isinstance(self.checkpoint, str) or not self.checkpoint:
            raise PerimeterDefenseError("checkpoint must name an imitation network (a .pt file)")
        if not self.sizes or any(
            isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_TEAM
            for n in self.sizes
        ):
            raise PerimeterDefenseError(
                f"sizes must be team sizes in [2, {MAX_TEAM}]; got {self.sizes!r}"
            )
        for name, top in (
            ("scenarios", MAX_BATCH),
            ("rollouts", MAX_BATCH),
            ("iterations", MAX_ITERATIONS),
            ("replan_every", 1000),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= top:
                raise PerimeterDefenseError(
                    f"{name} must be an integer in [1, {top}]; got {value!r}"
                )
        if self.rollouts < 2:
            raise PerimeterDefenseError(
                f"rollouts must be at least 2 (the advantage is taken within a scenario's games);"
                f" got {self.rollouts}"
            )
        if self.scenarios * self.rollouts > MAX_BATCH:
            raise PerimeterDefenseError(
                f"scenarios x rollouts must be at most {MAX_BATCH} games a batch;"
                f" got {self.scenarios} x {self.rollouts}"
            )
        for name, positive in (("lr", True), ("temperature", True), ("kl_weight", False)):
            check_number(name, getattr(self, name), positive)
        if not isinstance(self.fresh, bool):
            raise PerimeterDefenseError(f"fresh must be true or false; got {self.fresh!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PerimeterDefenseError(f"seed must be a non-negative integer; got {self.seed!r}")

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["sizes"] = list(self.sizes)
        return data
