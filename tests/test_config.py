"""``--config FILE`` for every command, run records that replay their run, one list syntax."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest

from perimeter_defense.cli import COMMANDS, build_parser, main
from perimeter_defense.cli.config import run_record_options


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_every_command_takes_config():
    parser = build_parser()
    for command in COMMANDS:
        args = parser.parse_args([command, "--help"][:1] + _required(command))
        assert hasattr(args, "config"), command


def _required(command: str) -> list[str]:
    return {
        "evaluate": ["--out", "x"],
        "reproduce": ["--out", "x"],
        "generate": ["--samples", "1", "--out", "x"],
        "train": ["--data", "d", "--out", "x"],
        "dagger": ["--out", "x"],
        "finetune": ["--out", "x"],
    }.get(command, [])


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_simulate_from_a_config_file_matches_the_command_line(capsys, tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    if suffix == ".toml":
        path.write_text('policy = "greedy"\nteam-size = 4\ngames = 2\nseed = 3\njson = true\n')
    else:
        path.write_text(json.dumps({"policy": "greedy", "team_size": 4, "games": 2, "seed": 3}))
    code, from_file, _ = run(capsys, "simulate", "--config", path, "--json")
    assert code == 0
    _, direct, _ = run(
        capsys, "simulate", "--policy", "greedy", "--team-size", 4, "--games", 2, "--seed", 3,
        "--json",
    )  # fmt: skip
    assert json.loads(from_file) == json.loads(direct)


def test_the_command_line_overrides_the_config_file(capsys, tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("team-size = 4\nseed = 3\n")
    code, out, _ = run(capsys, "simulate", "--config", path, "--seed", 5, "--json")
    assert code == 0
    data = json.loads(out)
    assert data["seed"] == 5 and data["defenders"] == 4


@pytest.mark.parametrize(
    "text, needle",
    [
        ("team-sise = 4\n", "'team-sise'"),
        ("team-size = 'four'\n", "--team-size"),
        ("json = 1\n", "--json is a switch"),
        ("intruder-strategy = 'sneaky'\n", "sneaky"),
        ("team-size = [1, 2]\n", "--team-size takes one value"),
        ("not toml at all [[\n", "not valid toml"),
        ("team-size = 3\nteam_size = 4\n", "gives --team-size twice"),
    ],
)
def test_a_bad_config_file_is_one_line_and_exit_code_2(capsys, tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--config", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and needle in err[0], err


def test_a_missing_or_foreign_config_file_is_refused(capsys, tmp_path):
    for path, needle in (
        (tmp_path / "none.toml", "does not exist"),
        (tmp_path / "a.yaml", ".toml"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(["simulate", "--config", str(path)])
        assert exc.value.code == 2 and needle in capsys.readouterr().err


def _rows(folder):
    rows = json.loads((folder / "results.json").read_text())
    rows = rows["rows"] if isinstance(rows, dict) else rows
    return [{k: v for k, v in row.items() if k != "wall_clock"} for row in rows]


def test_evaluate_replays_from_its_own_config_json(capsys, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    code, _, _ = run(
        capsys, "evaluate", "--policies", "expert", "greedy", "--sizes", "2,3", "--trials", 2,
        "--seed", 4, "--speed-ratio", 0.9, "--out", first, "--workers", 1, "--no-progress",
    )  # fmt: skip
    assert code == 0
    code, _, _ = run(capsys, "evaluate", "--config", first / "config.json", "--out", second)
    assert code == 0
    assert _rows(first) == _rows(second)
    a, b = (json.loads((f / "config.json").read_text()) for f in (first, second))
    assert a == b


def test_evaluate_config_json_with_per_policy_replanning_is_refused(capsys, tmp_path):
    path = tmp_path / "config.json"
    path.write_text(
        json.dumps(
            {"evaluation": {"policies": ["expert", "gnn"], "replan_every": {"expert": 3, "gnn": 2}}}
        )  # fmt: skip
    )
    with pytest.raises(SystemExit):
        main(["evaluate", "--config", str(path), "--out", str(tmp_path / "o")])
    assert "differs by policy" in capsys.readouterr().err


@pytest.mark.slow
def test_train_replays_from_its_own_config_json(capsys, tmp_path):
    data = tmp_path / "data"
    code, _, _ = run(
        capsys, "generate", "--samples", 60, "--team-size", 4, "--out", data, "--workers", 1,
        "--no-progress",
    )  # fmt: skip
    assert code == 0
    common = ["--epochs", 1, "--batch-size", 16, "--hops", 2, "--lr", 0.002, "--no-progress"]
    code, first, _ = run(capsys, "train", "--data", data, "--out", tmp_path / "a", *common)
    assert code == 0
    code, second, _ = run(
        capsys, "train", "--config", tmp_path / "a" / "config.json", "--out", tmp_path / "b",
        "--no-progress",
    )  # fmt: skip
    assert code == 0
    strip = [line.split("(")[0] for line in first.splitlines() if line.startswith("epoch")]
    again = [line.split("(")[0] for line in second.splitlines() if line.startswith("epoch")]
    assert strip == again and strip
    a = json.loads((tmp_path / "a" / "config.json").read_text())
    b = json.loads((tmp_path / "b" / "config.json").read_text())
    assert a["train_config"] == b["train_config"]


@pytest.mark.parametrize(
    "mode, sizes, trials",
    [("quick", None, None), ("quick", (2, 4), 1), ("full", (10, 20), None)],
)
def test_reproduce_json_gives_back_the_options_of_its_run(mode, sizes, trials):
    from perimeter_defense.experiments.report import sized_config

    config = sized_config(mode, sizes=sizes, trials=trials, seed=2)
    record = json.loads(json.dumps({"config": asdict(config), "timings": {}}))
    options = run_record_options("reproduce", record)
    assert options[mode] is True and options["seed"] == 2
    again = sized_config(mode, sizes=options.get("sizes"), trials=options.get("trials"), seed=2)
    assert again == config


@pytest.mark.parametrize(
    "argv, dest, expected",
    [
        (["demo", "--sizes", "10", "20"], "sizes", (10, 20)),
        (["demo", "--sizes", "10,20"], "sizes", (10, 20)),
        (["demo", "--policies", "expert,gnn", "greedy"], "policies", ("expert", "gnn", "greedy")),
        (["evaluate", "--out", "x", "--sizes", "10", "20"], "sizes", (10, 20)),
        (["evaluate", "--out", "x", "--sizes", "10,20"], "sizes", (10, 20)),
        (["evaluate", "--out", "x", "--policies", "expert", "gnn"], "policies", ("expert", "gnn")),
        (["reproduce", "--out", "x", "--sizes", "2", "4"], "sizes", (2, 4)),
        (["reproduce", "--out", "x", "--sizes", "2,4"], "sizes", (2, 4)),
    ],
)
def test_one_list_syntax_everywhere(argv, dest, expected):
    assert getattr(build_parser().parse_args(argv), dest) == expected


def test_lists_in_a_config_file_take_both_forms(tmp_path):
    from perimeter_defense.cli.config import config_defaults

    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    evaluate = sub.choices["evaluate"]  # type: ignore[index]
    for text in ('sizes = "10,20"\n', "sizes = [10, 20]\n", 'sizes = ["10", "20"]\n'):
        path = tmp_path / "c.toml"
        path.write_text(text)
        assert config_defaults(evaluate, "evaluate", str(path))["sizes"] == (10, 20)


def test_checkpoints_in_a_config_file_as_a_table_or_a_list(tmp_path):
    from perimeter_defense.cli.config import config_defaults

    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    evaluate = sub.choices["evaluate"]  # type: ignore[index]
    for text in ('[checkpoint]\ngnn = "a.pt"\n', 'checkpoint = ["gnn=a.pt"]\n'):
        path = tmp_path / "c.toml"
        path.write_text(text)
        assert config_defaults(evaluate, "evaluate", str(path))["checkpoint"] == ["gnn=a.pt"]


def _refusal(capsys, argv) -> str:
    try:
        code = main(argv)
    except SystemExit as exc:  # refusals of the config file exit from inside the parser
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("suffix, text", [(".toml", "trials = {}1{}"), (".json", '{{"a": {}1{}}}')])
def test_a_config_nested_too_deeply_is_refused(tmp_path, capsys, suffix, text):
    path = tmp_path / f"deep{suffix}"
    path.write_text(text.format("[" * 100_000, "]" * 100_000))
    assert "nested too deeply" in _refusal(capsys, ["simulate", "--config", str(path)])


def test_a_huge_value_is_cut_in_the_message(tmp_path, capsys):
    path = tmp_path / "big.toml"
    path.write_text(f'policy = ["{"x" * 1_000_000}"]\n')
    err = _refusal(capsys, ["simulate", "--config", str(path)])
    assert len(err) < 400 and "…" in err
    path.write_text(f'team-size = "{"9" * 1_000_000}"\n')
    err = _refusal(capsys, ["simulate", "--config", str(path)])
    assert len(err) < 400


@pytest.mark.parametrize(
    "record, needle",
    [
        ({"evaluation": {"policies": ["greedy"]}, "run": [1, 2]}, "run must be a table"),
        ({"evaluation": {"checkpoints": ["a.pt"]}}, "checkpoints must be a table"),
        ({"evaluation": {"replan_every": {"expert": [1]}}}, "replan_every must map"),
        ({"evaluation": {"policies": [["x"]], "replan_every": {"a": 2}}}, "policies must be"),
        ({"evaluation": {"replan_every": [1, 2]}}, "takes one value"),
    ],
)
def test_run_records_with_wrong_types_are_refused_in_one_line(tmp_path, capsys, record, needle):
    path = tmp_path / "config.json"
    path.write_text(json.dumps(record))
    err = _refusal(capsys, ["evaluate", "--config", str(path), "--out", str(tmp_path / "o")])
    assert needle in err


def test_a_misspelled_config_key_gets_the_closest_option(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("team-sise = 4\n")
    assert "did you mean --team-size?" in _refusal(capsys, ["simulate", "--config", str(path)])


def test_a_training_record_with_a_non_boolean_switch_is_refused(capsys, tmp_path):
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"train_config": {"payoff_feature": "yes"}}))
    with pytest.raises(SystemExit) as exc:
        main(
            ["train", "--config", str(path), "--data", str(tmp_path), "--out", str(tmp_path / "r")]
        )
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "payoff_feature" in err[0], err


@pytest.mark.parametrize(
    "command", ["simulate", "evaluate", "generate", "train", "dagger", "reproduce"]
)
@pytest.mark.parametrize("where", ["argv", ".toml", ".json"])
def test_every_command_refuses_a_seed_past_2_63_in_one_line(capsys, tmp_path, command, where):
    """``--seed 99999999999999999999999999`` (or ``seed =`` in a config file) is one line and
    exit code 2 in every command, never PyTorch's overflow; ``2**63 - 1`` is a seed."""
    from perimeter_defense.sim.bounds import MAX_SEED

    seed = 99999999999999999999999999
    argv = [command, *_required(command)]
    if where == "argv":
        argv += ["--seed", str(seed)]
    else:
        path = tmp_path / f"run{where}"
        path.write_text(f"seed = {seed}\n" if where == ".toml" else json.dumps({"seed": seed}))
        argv += ["--config", str(path)]
    err = _refusal(capsys, argv)
    assert "seed below 2**63" in err and "9999999999" in err
    args = build_parser().parse_args([command, *_required(command), "--seed", str(MAX_SEED)])
    assert args.seed == MAX_SEED
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, *_required(command), "--seed", str(MAX_SEED + 1)])
