"""The policy-gradient fine-tune of a coordination network: its records, its advantages, its
run folder (resumed to the same result) and its command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perimeter_defense.cli import main  # noqa: E402
from perimeter_defense.errors import PerimeterDefenseError  # noqa: E402
from perimeter_defense.learn import finetune as ft  # noqa: E402
from perimeter_defense.learn.coordination import load_coord  # noqa: E402
from perimeter_defense.learn.finetune_config import FinetuneConfig  # noqa: E402
from perimeter_defense.learn.paths import default_checkpoint  # noqa: E402
from perimeter_defense.policies.registry import make_policy  # noqa: E402

SHIPPED = str(default_checkpoint("gnn"))
TINY = FinetuneConfig(checkpoint=SHIPPED, sizes=(4,), scenarios=2, rollouts=2, iterations=2)


def test_each_recorded_decision_is_the_networks_choice_on_its_recorded_inputs():
    model, _ = load_coord(SHIPPED)
    config = FinetuneConfig(
        checkpoint=SHIPPED, sizes=(8,), scenarios=2, rollouts=2, temperature=1e-6
    )
    captures, decisions = ft.play_group(model, 6, config, seed=3)
    assert captures.shape == (config.scenarios * config.rollouts,)
    assert len(decisions) > 3
    with torch.no_grad():
        for d in decisions:
            logits = model(**d.inputs.torch()).numpy()
            keep = d.slot >= 0
            f = d.inputs.cmask.shape[1]
            best = np.where(d.inputs.cmask, logits[:, :f], -np.inf).argmax(-1)
            assert np.array_equal(d.slot[keep], best[keep])


def test_advantages_are_taken_within_each_scenarios_games():
    a = ft.advantages(np.array([3.0, 5.0, 10.0, 10.0, 0.0, 2.0]), rollouts=2)
    assert np.allclose(a.reshape(3, 2).sum(1), 0)
    assert a.std() == pytest.approx(1.0)
    assert a[2] == a[3] == 0
    assert np.array_equal(ft.advantages(np.full(4, 7.0), 2), np.zeros(4))


def test_a_run_writes_its_folder_and_an_interrupted_one_resumes_to_the_same_result(
    tmp_path, monkeypatch
):
    whole = ft.finetune(TINY, tmp_path / "whole", log=None)
    assert [h["iteration"] for h in whole] == [0, 1]
    names = {p.name for p in (tmp_path / "whole").iterdir()}
    assert {"config.json", "model.pt", "state.pt", "log.json"} <= names

    real_update = ft.update
    calls = []

    def stop_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_update(*args, **kwargs)

    monkeypatch.setattr(ft, "update", stop_second)
    with pytest.raises(KeyboardInterrupt):
        ft.finetune(TINY, tmp_path / "cut", log=None)
    monkeypatch.setattr(ft, "update", real_update)
    resumed = ft.finetune(TINY, tmp_path / "cut", log=None)

    def strip(history):
        return [{k: v for k, v in h.items() if k != "cpu_s"} for h in history]

    assert strip(resumed) == strip(whole)
    a, _ = load_coord(tmp_path / "whole" / "model.pt")
    b, _ = load_coord(tmp_path / "cut" / "model.pt")
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), name
    # the network plays as gnn-sampled and moved away from the imitation network
    make_policy("gnn-sampled", checkpoint=tmp_path / "whole" / "model.pt")
    start, _ = load_coord(SHIPPED)
    assert any(
        not torch.equal(x, y) for x, y in zip(a.state_dict().values(), start.state_dict().values())
    )


def test_a_folder_of_another_fine_tune_is_refused(tmp_path):
    ft.finetune(FinetuneConfig(**{**TINY.to_json(), "iterations": 1}), tmp_path, log=None)
    with pytest.raises(PerimeterDefenseError, match="other settings"):
        ft.finetune(FinetuneConfig(**{**TINY.to_json(), "lr": 1e-3}), tmp_path, log=None)


@pytest.mark.parametrize(
    "argv, word",
    [
        (["--rollouts", "1"], "rollouts"),
        (["--sizes", "1"], "sizes"),
        (["--temperature", "0"], "temperature"),
        (["--kl-weight", "-1"], "kl_weight"),
        (["--checkpoint", "nope.pt"], "does not exist"),
        (["--checkpoint", "model.txt"], ".pt"),
    ],
)
def test_bad_options_are_one_line_errors_and_leave_no_folder(tmp_path, capsys, argv, word):
    out = tmp_path / "run"
    assert main(["finetune", "--out", str(out), "--iterations", "1", *argv]) == 2
    err = capsys.readouterr().err
    assert word in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_command_line_runs_and_records_its_settings(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["finetune", "--out", str(out), "--sizes", "4", "--scenarios", "1", "--rollouts", "2"]
    assert main([*argv, "--iterations", "1"]) == 0
    record = json.loads((out / "config.json").read_text())
    assert record["config"]["sizes"] == [4] and record["config"]["checkpoint"] == SHIPPED
    assert "1 iterations" in capsys.readouterr().out
    assert (out / "curve.png").read_bytes()[:4] == b"\x89PNG"


def test_fresh_starts_from_new_weights_of_the_checkpoints_architecture(tmp_path):
    config = FinetuneConfig(**{**TINY.to_json(), "iterations": 1, "fresh": True, "kl_weight": 0.0})
    ft.finetune(config, tmp_path, log=None)
    trained, _ = load_coord(tmp_path / "model.pt")
    start, _ = load_coord(SHIPPED)
    assert trained.config == start.config
    distance = sum(
        float((x - y).abs().max())
        for x, y in zip(trained.state_dict().values(), start.state_dict().values())
    )
    assert distance > 1.0  # fresh weights, not one small step from the checkpoint's
    with pytest.raises(PerimeterDefenseError, match="fresh"):
        FinetuneConfig(checkpoint=SHIPPED, fresh="yes")
