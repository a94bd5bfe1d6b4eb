"""Fuzzing the command line and the file readers: bad input gives a clean error, never a
traceback or a hang.

Every loop draws its inputs from a seeded generator, records how many it tried, and asserts
the count, so a loop that silently stops early fails.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from perimeter_defense import PerimeterDefenseError, load_scenario, sample_scenario, save_scenario
from perimeter_defense.cli import build_parser, main

N_CLI_INPUTS = 160
N_SCENARIO_INPUTS = 400
N_CHECKPOINT_INPUTS = 60
#: seconds one fuzzed input may take before it counts as a hang
HANG_LIMIT = 30


@contextlib.contextmanager
def _time_limit(seconds: int, what: object):
    def on_alarm(signum, frame):
        raise TimeoutError(f"input did not finish within {seconds} s: {what!r}")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


# -- the command line -----------------------------------------------------------------------


def _options(command: str) -> dict[str, argparse.Action]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {
        a.option_strings[0]: a
        for a in sub.choices[command]._actions
        if a.option_strings and not isinstance(a, argparse._HelpAction)
    }


def _parse_bad(action: argparse.Action) -> list[str]:
    """Values argparse itself must refuse for the option, from its type."""
    kind = getattr(action.type, "__name__", "")
    if kind in ("_positive_int", "_non_negative_int"):
        return ["-1", "x", "1.5", "", "0x10"] + (["0"] if kind == "_positive_int" else [])
    if kind == "_size_list":
        return ["", ",", "2,,4", "0", "-2", "x", "2;4"]
    if kind == "_name_list":
        return ["", ",", "a,"]
    if kind == "_finite_float":
        return ["nan", "inf", "-inf", "x", "", "1e999"]
    if action.choices:
        return ["nosuch", ""]
    return []


def _semantic_bad(action: argparse.Action, tmp: Path) -> list[str]:
    """Values that parse but that the command must refuse before it starts working."""
    missing = str(tmp / "missing" / "nothing.bin")
    by_name = {
        "--dt": ["0.5", "-0.01", "0"],
        "--capture-radius": ["0", "-1"],
        "--speed-ratio": ["0", "-1"],
        "--t-max": ["0", "-1"],
        "--radius": ["0", "-1"],
        "--policy": ["nosuch", ""],
        "--policies": ["nosuch", "expert,nosuch"],
        "--intruder-strategy": ["sneaky", ""],
        "--scenario-family": ["donut", ""],
        "--dagger-policy": ["nosuch"],
        "--scenario": [missing, str(tmp)],
        "--data": [missing],
        "--checkpoint": (
            [f"gnn={missing}", "no-equals-sign", "=x"]
            if isinstance(action, argparse._AppendAction)
            else [missing]
        ),
        "--dagger-checkpoint": [missing],
        "--dagger-round": ["2"],
        "--render": ["view.jpg"],
        "--render-3d": ["view.txt"],
        "--animate": ["film.mp4"],
        "--json": ["report.txt"],
        "--export": ["weights.bin"],
    }
    if isinstance(action, argparse._StoreTrueAction):
        return []
    return by_name.get(action.option_strings[0], [])


def _safe_base(command: str, tmp: Path) -> list[str] | None:
    """Small valid arguments, so an input that passes validation still finishes quickly.

    ``None``: the command has no small form; every input for it carries a value that argparse
    itself refuses.
    """
    out = str(tmp / f"{command}-out")
    return {
        "simulate": ["--team-size", "3", "--t-max", "0.2", "--no-progress"],
        "demo": ["--sizes", "2", "--policies", "expert", "--t-max", "0.2", "--out", out],
        "evaluate": [
            "--sizes",
            "2",
            "--trials",
            "1",
            "--policies",
            "expert",
            "--workers",
            "1",
            "--t-max",
            "0.2",
            "--out",
            out,
            "--no-progress",
        ],
        "generate": [
            "--samples",
            "4",
            "--team-size",
            "2",
            "--workers",
            "1",
            "--out",
            out,
            "--no-progress",
        ],
        "train": [
            "--data",
            str(tmp / "no-dataset"),
            "--out",
            out,
            "--epochs",
            "1",
            "--no-progress",
        ],
    }.get(command)


def _fuzzed_argv(rng: np.random.Generator, tmp: Path) -> tuple[list[str], bool]:
    """A command line with at least one bad value; also whether it should pass argparse."""
    commands = _commands()
    command = commands[rng.integers(len(commands))]
    options = _options(command)
    base = _safe_base(command, tmp)
    argv = list(base) if base is not None else []
    semantic = [(o, v) for o, a in options.items() for v in _semantic_bad(a, tmp)]
    # half the inputs get past argparse, to reach each command's own validation
    parses = base is not None and bool(semantic) and rng.random() < 0.5
    if parses:
        for _ in range(rng.integers(1, 3)):
            opt, value = semantic[rng.integers(len(semantic))]
            argv += [opt, value]
        return [command, *argv], True
    if base is None:
        # a value argparse refuses, so the command never starts its (long) work
        typed = [a for a in options.values() if _parse_bad(a)]
        if typed:
            action = typed[rng.integers(len(typed))]
            values = _parse_bad(action)
            argv += [action.option_strings[0], values[rng.integers(len(values))]]
        else:
            argv.append("--no-such-option")
    for _ in range(rng.integers(1, 4)):
        move = rng.integers(6)
        if move <= 2:  # a bad value for a real option (the last one given wins in argparse)
            bad = [(o, v) for o, a in options.items() for v in _parse_bad(a)] + semantic
            if bad:
                opt, value = bad[rng.integers(len(bad))]
                argv += [opt, value] if value != "" or rng.random() < 0.5 else [opt]
        elif move == 3:  # an option that does not exist
            real = list(options)
            argv.append(real[rng.integers(len(real))] + "x" if real else "--nosuch")
            if rng.random() < 0.5:
                argv.append("1")
        elif move == 4:  # a stray positional argument
            argv.append(["extra", "1", "-", "--"][rng.integers(4)])
        else:  # a required option dropped, or its value left out
            required = [o for o, a in options.items() if a.required and o in argv]
            if required:
                opt = required[rng.integers(len(required))]
                k = argv.index(opt)
                del argv[k : k + (2 if rng.random() < 0.7 else 1)]
            else:
                argv.append(list(options)[0] if options else "--nosuch")
    return [command, *argv], False


def _commands() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices)


def _run_main(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse refuses: exit code 2 after its one-line message
            code = exc.code if isinstance(exc.code, int) else 1
    return code, err.getvalue()


def _check_clean(argv: list[str], code: int, err: str) -> None:
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1, (argv, err)
        assert "error" in lines[0], (argv, err)


def test_fuzz_cli_in_process(tmp_path):
    rng = np.random.default_rng(20240611)
    tried, refused, parsed = 0, 0, 0
    for _ in range(N_CLI_INPUTS):
        argv, parses = _fuzzed_argv(rng, tmp_path)
        with _time_limit(HANG_LIMIT, argv):
            code, err = _run_main(argv)
        _check_clean(argv, code, err)
        tried += 1
        refused += code == 2
        parsed += parses
    assert tried == N_CLI_INPUTS
    assert parsed >= N_CLI_INPUTS // 5  # a fair share reaches the commands' own checks
    assert refused >= 0.9 * N_CLI_INPUTS  # nearly every fuzzed input is bad by construction


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["nosuch-command"],
        ["simulate", "--team-size"],
        ["simulate", "--dt", "nan", "--team-size", "2"],
        ["simulate", "--team-size", "3", "--t-max", "0.1", "--policy", "nosuch"],
        ["simulate", "--scenario", "{}"],
        ["evaluate", "--sizes", "2", "--out"],
        ["generate", "--samples", "0", "--out", "x"],
        ["train", "--data", "/nonexistent/data", "--out", "x", "--model", "transformer"],
        ["reproduce", "--quick", "--full", "--out", "x"],
        ["benchmark", "--json", "figures.txt"],
    ],
)
def test_cli_refuses_cleanly(argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with _time_limit(HANG_LIMIT, argv):
        code, err = _run_main(argv)
    assert code == 2
    _check_clean(argv, code, err)


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--team-size", "x"],
        ["simulate", "--team-size", "2", "--t-max", "0.1", "--intruder-strategy", "sneaky"],
        ["train", "--data", "/nonexistent/data", "--out", "run"],
    ],
)
def test_cli_refuses_cleanly_in_a_fresh_process(argv, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "perimeter_defense.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    _check_clean(argv, proc.returncode, proc.stderr)


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--team-size", "2", "--t-max", "0.1", "--save-scenario", "{blocked}/s.json"],
        [
            "evaluate",
            "--sizes",
            "2",
            "--trials",
            "1",
            "--policies",
            "expert",
            "--workers",
            "1",
            "--t-max",
            "0.1",
            "--out",
            "{blocked}",
            "--no-progress",
        ],
        [
            "generate",
            "--samples",
            "2",
            "--team-size",
            "2",
            "--workers",
            "1",
            "--out",
            "{blocked}",
            "--no-progress",
        ],
        ["demo", "--sizes", "2", "--policies", "expert", "--t-max", "0.1", "--out", "{blocked}"],
    ],
)
def test_unwritable_output_is_a_clean_error(argv, tmp_path):
    blocked = tmp_path / "a-file"
    blocked.write_text("in the way\n")
    argv = [a.replace("{blocked}", str(blocked)) for a in argv]
    with _time_limit(HANG_LIMIT, argv):
        code, err = _run_main(argv)
    assert code == 2
    _check_clean(argv, code, err)


# -- the scenario reader --------------------------------------------------------------------


def _random_json(rng: np.random.Generator, depth: int = 0):
    kind = rng.integers(9 if depth < 4 else 6)
    if kind == 0:
        return None
    if kind == 1:
        return bool(rng.integers(2))
    if kind == 2:
        return int(rng.integers(-(10**6), 10**6))
    if kind == 3:
        return float(rng.choice([0.0, -0.0, 1e-300, 1e300, -1.5, 0.5, 2.0, np.pi]))
    if kind == 4:
        return ["", "radius", "nan", "\u00e9\u4e2d", "[1, 2]"][rng.integers(5)]
    if kind == 5:
        return float(rng.normal() * 10.0 ** rng.integers(-5, 6))
    if kind in (6, 7):
        return [_random_json(rng, depth + 1) for _ in range(rng.integers(0, 4))]
    keys = ["radius", "defenders", "intruders", "speed_ratio", "dt", "capture_radius", "extra"]
    return {
        keys[rng.integers(len(keys))]: _random_json(rng, depth + 1)
        for _ in range(rng.integers(0, 5))
    }


def _mutated_scenario(rng: np.random.Generator, valid: dict) -> dict:
    doc = json.loads(json.dumps(valid))
    key = ["radius", "defenders", "intruders", "speed_ratio", "dt", "capture_radius", "unknown"][
        rng.integers(7)
    ]
    move = rng.integers(6)
    if move == 0:
        doc.pop(key, None)
    elif move == 1:
        doc[key] = _random_json(rng, 2)
    elif move == 2 and key in ("defenders", "intruders") and doc[key]:
        # one coordinate broken: out of range, inside the dome, wrong arity, wrong type
        row = doc[key][rng.integers(len(doc[key]))]
        row[rng.integers(2)] = [-1.0, 2.0, 0.0, 1e308, "1", None, True, [0.5]][rng.integers(8)]
        if rng.random() < 0.2:
            row.append(0.0)
    elif move == 3:
        doc[key] = [0.0, -1.0, 1e-320, 1e308, float("nan"), float("inf")][rng.integers(6)]
    elif move == 4:
        doc = [doc] if rng.random() < 0.5 else list(doc.values())
    return doc


def _scenario_inputs(rng: np.random.Generator, valid_text: str):
    """Random documents, mutated scenarios, truncations and raw bytes, one at a time."""
    valid = json.loads(valid_text)
    extremes = [
        b"[" * 100_000,  # deeper than the parser's recursion limit
        b'{"radius": ' + b"7" * 5000 + b"}",  # more digits than Python converts to int
        b'{"radius": 1' + b"0" * 400 + b', "defenders": [], "intruders": []}',
        b'{"radius": 1, "defenders": [[0, 0]], "intruders": [[1' + b"0" * 400 + b", 0]]}",
        b'{"radius": NaN, "defenders": [], "intruders": []}',
        b'{"radius": Infinity, "defenders": [], "intruders": []}',
        b"\xff\xfe\x00{",
        b"",
        b"\x00" * 16,
        b'{"radius": 1, "radius": 2, "defenders": [], "intruders": []}',
    ]
    yield from extremes
    encoded = valid_text.encode()
    while True:
        move = rng.integers(5)
        if move == 0:
            yield json.dumps(_random_json(rng)).encode()
        elif move == 1:
            yield json.dumps(_mutated_scenario(rng, valid)).encode()
        elif move == 2:
            yield encoded[: rng.integers(len(encoded))]
        elif move == 3:
            yield bytes(rng.integers(0, 256, rng.integers(0, 64), dtype=np.uint8))
        else:
            data = bytearray(encoded)
            for _ in range(rng.integers(1, 4)):
                data[rng.integers(len(data))] = int(rng.integers(32, 127))
            yield bytes(data)


def test_fuzz_scenario_reader(tmp_path):
    source = sample_scenario(3, 4, seed=1)
    source.overrides["dt"] = 0.005
    valid_path = tmp_path / "valid.json"
    save_scenario(source, valid_path)
    valid_text = valid_path.read_text()
    rng = np.random.default_rng(7)
    tried, loaded = 0, 0
    path = tmp_path / "fuzzed.json"
    for data in _scenario_inputs(rng, valid_text):
        if tried == N_SCENARIO_INPUTS:
            break
        path.write_bytes(data)
        with _time_limit(HANG_LIMIT, data[:80]):
            try:
                scenario = load_scenario(path)
            except PerimeterDefenseError as exc:
                assert "\n" not in str(exc)
            else:
                loaded += 1
                assert scenario.games == 1
                assert np.isfinite(scenario.defenders).all()
                assert np.isfinite(scenario.intruders).all()
        tried += 1
    assert tried == N_SCENARIO_INPUTS
    assert 0 < loaded < tried


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[" * 100_000, "nested too deeply"),
        ('{"radius": ' + "7" * 5000 + "}", "lacks the key"),
        ('{"radius": 1' + "0" * 400 + ', "defenders": [], "intruders": []}', "radius"),
        ('{"radius": 1, "defenders": [[0, 1' + "0" * 400 + ']], "intruders": []}', "finite"),
    ],
)
def test_scenario_reader_refuses_extreme_json(tmp_path, text, needle):
    path = tmp_path / "extreme.json"
    path.write_text(text)
    with pytest.raises(PerimeterDefenseError, match=needle):
        load_scenario(path)


def test_fuzzed_scenarios_through_the_cli(tmp_path):
    # a few fuzzed files all the way through `simulate --scenario`
    valid = tmp_path / "valid.json"
    save_scenario(sample_scenario(2, 2, seed=3), valid)
    rng = np.random.default_rng(11)
    inputs = _scenario_inputs(rng, valid.read_text())
    tried = 0
    for k in range(30):
        path = tmp_path / f"s{k}.json"
        path.write_bytes(next(inputs))
        argv = ["simulate", "--scenario", str(path), "--t-max", "0.1", "--json"]
        with _time_limit(HANG_LIMIT, argv):
            code, err = _run_main(argv)
        _check_clean(argv, code, err)
        tried += 1
    assert tried == 30


# -- the checkpoint reader ------------------------------------------------------------------


def _real_checkpoint(tmp: Path) -> Path:
    """A checkpoint as the package writes it: a shipped one, or a fresh untrained network."""
    from dataclasses import asdict

    from perimeter_defense.learn import checkpoint, training

    learned = pytest.importorskip("perimeter_defense.learn.learned")
    shipped = (
        sorted(Path(learned.PRETRAINED).glob("*.pt")) if hasattr(learned, "PRETRAINED") else []
    )
    if shipped:
        return shipped[0]
    from perimeter_defense.learn.features import FeatureConfig, input_dim
    from perimeter_defense.learn.models import ModelConfig, build_model
    from perimeter_defense.sim.perception import PerceptionConfig

    perception, features = PerceptionConfig(), FeatureConfig()
    config = ModelConfig(
        input_dim=input_dim(
            perception.n_intruder_features, perception.n_defender_features, features
        ),
        n_candidates=perception.n_intruder_features,
    )
    payload = {
        "format": checkpoint.CHECKPOINT_FORMAT,
        "model_config": config.to_dict(),
        "feature_config": asdict(features),
        "perception": training._perception_dict(perception),
        "state_dict": build_model(config).state_dict(),
    }
    path = tmp / "fresh.pt"
    checkpoint.save_checkpoint(path, payload)
    return path


# random bytes can look like a pickle of a newer protocol; torch warns before refusing them
@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_fuzz_checkpoint_reader(tmp_path):
    checkpoint = pytest.importorskip("perimeter_defense.learn.checkpoint")
    load_checkpoint = checkpoint.load_checkpoint
    import torch

    real = _real_checkpoint(tmp_path)
    load_checkpoint(real)  # the untouched file loads
    blob = real.read_bytes()
    rng = np.random.default_rng(5)
    crafted = []
    for obj in (
        [1, 2, 3],
        {"format": "something-else"},
        {"format": checkpoint.CHECKPOINT_FORMAT},
        {
            "format": checkpoint.CHECKPOINT_FORMAT,
            "model_config": {"kind": "gnn"},
            "feature_config": {},
            "perception": {},
            "state_dict": {"w": torch.zeros(2)},
        },
    ):
        buffer = io.BytesIO()
        torch.save(obj, buffer)
        crafted.append(buffer.getvalue())
    path = tmp_path / "fuzzed.pt"
    tried, refused = 0, 0
    for k in range(N_CHECKPOINT_INPUTS):
        if k < len(crafted):
            data = crafted[k]
        elif k % 3 == 0:
            data = bytes(rng.integers(0, 256, rng.integers(0, 4096), dtype=np.uint8))
        elif k % 3 == 1:
            data = blob[: rng.integers(len(blob))]
        else:  # a few flipped bytes: either refused or read, never a traceback
            mutable = bytearray(blob)
            for _ in range(rng.integers(1, 8)):
                mutable[rng.integers(len(mutable))] = int(rng.integers(256))
            data = bytes(mutable)
        path.write_bytes(data)
        with _time_limit(HANG_LIMIT, k):
            try:
                load_checkpoint(path)
            except PerimeterDefenseError:
                refused += 1
            else:
                assert k % 3 == 2 and k >= len(crafted), f"input {k} was accepted"
        tried += 1
    assert tried == N_CHECKPOINT_INPUTS
    assert refused >= 2 * N_CHECKPOINT_INPUTS // 3 - 2
    with pytest.raises(PerimeterDefenseError):
        load_checkpoint(tmp_path / "missing.pt")
    with pytest.raises(PerimeterDefenseError):
        load_checkpoint(tmp_path)


def test_a_checkpoint_zip_bomb_is_refused_before_torch_reads_it(tmp_path):
    checkpoint = pytest.importorskip("perimeter_defense.learn.checkpoint")
    path = tmp_path / "bomb.pt"  # a torch archive whose one tensor is 300 MiB of zeros
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        archive.writestr("archive/data.pkl", b"\x80\x02}q\x00.")
        with archive.open("archive/data/0", "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(300):
                f.write(chunk)
    with pytest.raises(PerimeterDefenseError, match="would decompress to over 268,435,456"):
        checkpoint.load_checkpoint(path)


# -- trajectory files (simulate --replay) ---------------------------------------------------


@pytest.fixture(scope="module")
def trajectory_arrays(tmp_path_factory):
    from perimeter_defense.experiments.recording import play_recorded
    from perimeter_defense.policies.registry import make_policy

    path = tmp_path_factory.mktemp("replay") / "game.npz"
    _, trajectory = play_recorded(
        sample_scenario(3, seed=0), make_policy("expert"), meta={"policy": "expert"}
    )
    trajectory.save(path)
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _replay(tmp_path, arrays) -> tuple[int, str]:
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    code, err = _run_main(["simulate", "--replay", str(path)])
    return code, err


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"length": np.array([0])}, "'length' must lie in"),
        ({"meta": np.array("{not json")}, "'meta' is not JSON"),
        ({"meta": np.array('{"seed": 1, "seed": 2}')}, "'meta': the key 'seed' is given twice"),
        ({"defenders_xyz": np.zeros((1, 2, 3))}, "'defenders_xyz' is float64[1, 2, 3]"),
        ({"meta": np.array('{"policy": 5}')}, "meta 'policy' must be str"),
        ({"meta": np.array("[1, 2]")}, "must be a JSON object"),
        ({"dt": np.array(np.nan)}, "'dt' must be one positive finite number"),
        ({"dt": np.array("0.01")}, "'dt' must hold numbers"),
        ({"radius": np.array([1.0, 2.0])}, "'radius' must be one positive"),
        ({"radius": np.array(1e300)}, "'radius' must be at most"),
        ({"defender_alive": np.array([1.0])}, "'defender_alive' must hold booleans"),
        ({"event_kind": np.array([7])}, "'event_kind'"),
    ],
)
def test_malformed_replays_are_refused_in_one_line(tmp_path, trajectory_arrays, change, needle):
    code, err = _replay(tmp_path, {**trajectory_arrays, **change})
    assert code == 2 and needle in err and err.count("\n") == 1, err


@pytest.mark.parametrize(
    "key, bad",
    [("defenders", np.nan), ("intruders", np.inf), ("time", np.nan), ("defenders_xyz", np.nan)],
)
def test_nan_or_inf_positions_and_times_in_a_replay_are_refused(
    tmp_path, trajectory_arrays, key, bad
):
    values = trajectory_arrays[key].copy()
    values.flat[-1] = bad
    code, err = _replay(tmp_path, {**trajectory_arrays, key: values})
    assert code == 2 and f"{key!r} must be finite" in err and err.count("\n") == 1


def test_fuzz_replay_reader(tmp_path, trajectory_arrays):
    from perimeter_defense.sim.trajectory import load_trajectory

    good = tmp_path / "good.npz"
    np.savez_compressed(good, **trajectory_arrays)
    load_trajectory(good)
    blob = good.read_bytes()
    rng = np.random.default_rng(11)
    path = tmp_path / "fuzzed.npz"
    tried, refused = 0, 0
    for k in range(N_CHECKPOINT_INPUTS):
        if k % 3 == 0:
            data = bytes(rng.integers(0, 256, rng.integers(0, 4096), dtype=np.uint8))
        elif k % 3 == 1:
            data = blob[: rng.integers(len(blob))]
        else:
            mutable = bytearray(blob)
            for _ in range(rng.integers(1, 8)):
                mutable[rng.integers(len(mutable))] = int(rng.integers(256))
            data = bytes(mutable)
        path.write_bytes(data)
        with _time_limit(HANG_LIMIT, k):
            try:
                load_trajectory(path)
            except PerimeterDefenseError as exc:
                assert "\n" not in str(exc) and "allow_pickle" not in str(exc)
                refused += 1
        tried += 1
    assert tried == N_CHECKPOINT_INPUTS
    assert refused >= 2 * N_CHECKPOINT_INPUTS // 3


@pytest.mark.parametrize("kind", ["fifo", "zero", "missing"])
def test_a_replay_that_is_not_a_regular_file_is_refused(tmp_path, kind):
    path = tmp_path / "p.npz"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "zero":
        path.symlink_to("/dev/zero")
    with _time_limit(HANG_LIMIT, kind):
        code, err = _run_main(["simulate", "--replay", str(path)])
    assert code == 2 and err.startswith("perimeter-defense simulate: error: --replay")
    assert ("does not exist" if kind == "missing" else "not a regular file") in err


# -- the results log of evaluate ------------------------------------------------------------


def _evaluate(tmp_path) -> tuple[int, str]:
    return _run_main(
        ["evaluate", "--policies", "greedy", "--sizes", "2", "--trials", "1", "--t-max", "0.05",
         "--workers", "1", "--no-progress", "--out", str(tmp_path)]
    )  # fmt: skip


def test_a_results_log_linked_to_dev_zero_is_refused(tmp_path):
    (tmp_path / "results.jsonl").symlink_to("/dev/zero")
    code, err = _evaluate(tmp_path)
    assert code == 2 and "symbolic link" in err and err.count("\n") == 1


def test_a_results_log_is_never_appended_through_a_link(tmp_path):
    victim = tmp_path / "victim.jsonl"
    victim.write_text("")
    (tmp_path / "results.jsonl").symlink_to(victim)
    code, err = _evaluate(tmp_path)
    assert code == 2 and victim.read_text() == ""


@pytest.mark.parametrize(
    "line, needle",
    [
        ('{"key": ["k"], "row": {}}', "the key must be a string"),
        ('{"key": "k", "row": [1]}', "a row must be a JSON object"),
        ('{"key": "k", "row": {"policy": "greedy"}}', "the row lacks"),
    ],
)
def test_bad_rows_in_the_results_log_are_refused_naming_the_line(tmp_path, line, needle):
    (tmp_path / "results.jsonl").write_text(f"\n{line}\n")
    code, err = _evaluate(tmp_path)
    assert code == 2 and "line 2" in err and needle in err and err.count("\n") == 1, err


def test_a_row_of_the_wrong_type_is_refused(tmp_path):
    code, _ = _evaluate(tmp_path)
    assert code == 0
    log = tmp_path / "results.jsonl"
    entry = json.loads(log.read_text().splitlines()[0])
    entry["row"]["captures"] = "many"
    log.write_text(json.dumps(entry) + "\n")
    code, err = _evaluate(tmp_path)
    assert code == 2 and "'captures' must be an integer; got 'many'" in err
