"""The team's coverage loss (learn/coordination_training.py): agrees with a slow loop on random
batches, does not care who takes an intruder, and trains."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perimeter_defense.errors import PerimeterDefenseError  # noqa: E402
from perimeter_defense.learn.coordination import CoordConfig  # noqa: E402
from perimeter_defense.learn.coordination_training import coverage_loss  # noqa: E402
from perimeter_defense.learn.dagger import collect, train_model  # noqa: E402
from perimeter_defense.learn.dagger_config import DaggerConfig  # noqa: E402
from perimeter_defense.policies.expert import ExpertPolicy  # noqa: E402


def coverage_reference(logits, label, cmask, cpos, per_state, temperature):
    """The loss intruder by intruder, in plain Python."""
    t, f = cmask.shape
    q = torch.softmax(logits / temperature, -1).tolist()
    miss: dict = {}
    for d in range(t):
        for k in range(f):
            if cmask[d, k]:
                key = (d // per_state, *cpos[d, k].tolist())
                miss[key] = miss.get(key, 1.0) * (1 - min(q[d][k], 1 - 1e-6))
    wanted = {
        (d // per_state, *cpos[d, int(label[d])].tolist())
        for d in range(t)
        if 0 <= label[d] < f and cmask[d, int(label[d])]
    }
    if not wanted:
        return 0.0
    return sum(-math.log(max(1 - miss[key], 1e-6)) for key in wanted) / len(wanted)


def random_batch(rng, states, per_state, f, intruders):
    """Defenders holding random subsets of their state's intruders as candidates."""
    t = states * per_state
    points = rng.normal(size=(states, intruders, 2)).astype(np.float32)
    cpos = np.zeros((t, f, 2), np.float32)
    cmask = np.zeros((t, f), bool)
    for d in range(t):
        k = int(rng.integers(0, min(f, intruders) + 1))
        held = rng.choice(intruders, size=k, replace=False)
        cpos[d, :k] = points[d // per_state, held]
        cmask[d, :k] = True
    label = np.where(
        rng.random(t) < 0.2, -1, rng.integers(0, f + 1, size=t)
    )  # hold (f) and ignored (-1) rows too
    logits = rng.normal(size=(t, f + 1)).astype(np.float32) * 2
    return (
        torch.from_numpy(logits),
        torch.from_numpy(label),
        torch.from_numpy(cmask),
        torch.from_numpy(cpos),
    )


@pytest.mark.parametrize("seed", range(6))
def test_coverage_loss_equals_the_slow_loop(seed):
    rng = np.random.default_rng(seed)
    per_state, temperature = int(rng.integers(1, 6)), float(rng.choice([0.25, 1.0]))
    batch = random_batch(rng, int(rng.integers(1, 4)), per_state, 4, int(rng.integers(1, 7)))
    got = float(coverage_loss(*batch, per_state, temperature))
    assert got == pytest.approx(coverage_reference(*batch, per_state, temperature), rel=1e-5)


def test_coverage_does_not_care_who_takes_an_intruder():
    # two defenders, one intruder labelled for the first: the loss is the same whichever of
    # them is sure to take it, and the same intruder in another state is another intruder
    cmask = torch.ones(2, 1, dtype=torch.bool)
    cpos = torch.zeros(2, 1, 2)
    label = torch.tensor([0, 1])
    first = torch.tensor([[9.0, -9.0], [-9.0, 9.0]])
    second = torch.tensor([[-9.0, 9.0], [9.0, -9.0]])
    a = coverage_loss(first, label, cmask, cpos, 2, 1.0)
    b = coverage_loss(second, label, cmask, cpos, 2, 1.0)
    assert float(a) == pytest.approx(float(b)) and float(a) < 1e-5
    nobody = coverage_loss(second, label, cmask, cpos, 1, 1.0)  # two states: the first misses
    assert float(nobody) > 5


def test_coverage_loss_is_zero_without_labelled_intruders_and_keeps_its_graph():
    logits = torch.zeros(3, 3, requires_grad=True)
    loss = coverage_loss(
        logits,
        torch.tensor([-1, 2, -1]),
        torch.ones(3, 2, dtype=torch.bool),
        torch.zeros(3, 2, 2),
        3,
        0.25,
    )
    loss.backward()
    assert float(loss) == 0.0 and logits.grad is not None


def test_training_with_the_coverage_loss_logs_it():
    data = collect(ExpertPolicy(), 10, games=2, seed=5, record_every=60, replan_every=10)
    _, info = train_model(
        {10: data}, CoordConfig(hidden=8, message=8), epochs=1, log=None, coverage_weight=1.0
    )
    row = info["history"][0]
    assert np.isfinite(row["coverage_loss"]) and row["coverage_loss"] >= 0


@pytest.mark.parametrize("field, value", [("coverage_weight", -1.0), ("coverage_temperature", 0.0)])
def test_bad_coverage_settings_are_refused_by_name(field, value):
    with pytest.raises(PerimeterDefenseError, match=field):
        DaggerConfig(**{field: value})
