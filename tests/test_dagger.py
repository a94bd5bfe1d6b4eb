"""DAgger training of the coordination policy: the recipe, its command line, its run folder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from perimeter_defense import cli  # noqa: E402
from perimeter_defense.errors import PerimeterDefenseError  # noqa: E402
from perimeter_defense.io import exclusive_lock  # noqa: E402
from perimeter_defense.learn import dagger  # noqa: E402
from perimeter_defense.learn.dagger import (  # noqa: E402
    check_round,
    collect,
    round_bytes,
    run_dagger,
)
from perimeter_defense.learn.dagger_config import (  # noqa: E402
    DaggerConfig,
    format_sizes,
    parse_sizes,
)
from perimeter_defense.policies.expert import ExpertPolicy  # noqa: E402
from perimeter_defense.sim.rules import Rules  # noqa: E402

#: A recipe small enough to run in a few seconds: two team sizes, one game each, two rounds.
TINY = DaggerConfig(
    rounds=1,
    sizes=((3, 1), (4, 1)),
    record_every=20,
    epochs=1,
    epochs_later=1,
    hidden=8,
    message=8,
    rounds_mp=1,
)
#: The expert's round alone, at one team size.
ONE_ROUND = replace(TINY, rounds=0, sizes=((3, 1),))
TINY_ARGS = [
    "--rounds", "1", "--sizes", "3:1,4:1", "--record-every", "20", "--epochs", "1",
    "--epochs-later", "1", "--hidden", "8", "--message", "8", "--rounds-mp", "1",
]  # fmt: skip


def files(folder: Path) -> dict[str, bytes]:
    """Every output of a run folder but the text log and the manifest (they hold times)."""
    return {
        p.name: p.read_bytes()
        for p in sorted(folder.iterdir())
        if p.is_file() and p.name not in ("log.txt", "manifest.json", ".dagger.lock")
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, bytes]:
    """The files of an uninterrupted tiny run."""
    out = tmp_path_factory.mktemp("reference")
    run_dagger(TINY, out, export=out / "exported.pt", log=None)
    return files(out)


# -- the recipe and its command line --------------------------------------------------------


@pytest.mark.parametrize(
    "options",
    [
        {"epochs": 0},
        {"epochs": -5},
        {"record_every": 0},
        {"rounds": -1},
        {"sizes": ()},
        {"sizes": ((0, 1),)},
        {"sizes": ((4, 0),)},
        {"sizes": ((4, 1), (4, 2))},
        {"lr": float("nan")},
        {"max_states": 0},
        {"expert_sees": "some"},
        {"lengths": "feet"},
        {"rounds": 10**9},
        {"epochs": 10**9},
        {"epochs_last": 10**9},
        {"rollout_replan_every": 0},
        {"sizes": ((10, 1, 0),)},
        {"sizes": ((10, 1, 2, 3),)},
    ],
)
def test_config_refuses_bad_values(options):
    with pytest.raises(PerimeterDefenseError):
        DaggerConfig(**options)


def test_sizes_parse_and_refuse_in_one_line():
    assert parse_sizes("10:48, 40:12") == ((10, 48), (40, 12))
    assert parse_sizes("10:48,1000:1:200") == ((10, 48), (1000, 1, 200))
    assert format_sizes(parse_sizes("10:48,1000:1:200")) == "10:48,1000:1:200"
    config = DaggerConfig(sizes=parse_sizes("10:48,1000:1:200"), record_every=7)
    assert (config.every(10), config.every(1000)) == (7, 200)
    for bad, message in (
        ("10", "N:GAMES"),
        ("10:1:2:3", "N:GAMES"),
        ("10:1:0", "record interval"),
        ("10:abc", "integers"),
        ("0:1", "team size"),
        ("4:0", "games"),
        ("4:1,4:2", "twice"),
    ):
        with pytest.raises(PerimeterDefenseError, match=message):
            parse_sizes(bad)


@pytest.mark.parametrize(
    "argv",
    [
        ["--sizes", "10"],
        ["--sizes", "10:abc"],
        ["--sizes", "0:1"],
        ["--sizes", "4:0"],
        ["--epochs", "0"],
        ["--epochs", "-5"],
        ["--record-every", "0"],
        ["--rounds", "-1"],
        ["--lr", "inf"],
        ["--hidden", "100000"],
        ["--no-such-option"],
    ],
)
def test_cli_refuses_bad_options_in_one_line(argv, tmp_path, capsys):
    out = tmp_path / "run"
    assert _main(["dagger", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in err
    assert not out.exists()


def _main(argv: list[str]) -> int:
    """The command's exit code, whether argparse exits or the command returns."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def test_help_shows_defaults_and_config(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["dagger", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 3)" in text and "(default: 10:48,20:24,40:12,100:4)" in text
    assert "--config" in text and "--preset" in text


def test_preset_reaches_the_recorded_games(tmp_path):
    """--preset calibrated gives the rules of the rollouts (intruders on the annulus)."""
    args = cli.build_parser().parse_args(
        ["dagger", "--out", str(tmp_path), "--preset", "calibrated"]
    )
    from perimeter_defense.cli.dagger import dagger_config

    config = dagger_config(args)
    assert config.rules == Rules.from_options(preset="calibrated")
    default = collect(ExpertPolicy(), 3, 1, seed=5, record_every=50, replan_every=10)
    calibrated = collect(
        ExpertPolicy(), 3, 1, seed=5, record_every=50, replan_every=10, rules=config.rules
    )
    assert not np.array_equal(default["cand"][0], calibrated["cand"][0])


def test_a_config_file_gives_the_options(tmp_path):
    path = tmp_path / "recipe.toml"
    path.write_text('sizes = "3:1"\nepochs = 2\nwarm-start = true\n')
    parser = cli.build_parser()
    cli._apply_config(parser, ["dagger", "--config", str(path)])
    args = parser.parse_args(["dagger", "--out", str(tmp_path / "run")])
    assert args.sizes == ((3, 1),) and args.epochs == 2 and args.warm_start


def test_one_evaluate_accuracy_in_the_package():
    root = Path(dagger.__file__).parents[1]
    found = [
        p for p in root.rglob("*.py") if "def evaluate_accuracy(" in p.read_text(encoding="utf-8")
    ]
    assert len(found) == 1, found


# -- determinism, atomic files and resume ---------------------------------------------------


def test_two_runs_give_identical_files(reference, tmp_path):
    run_dagger(TINY, tmp_path, export=tmp_path / "exported.pt", log=None)
    assert files(tmp_path) == reference
    assert reference["exported.pt"] == reference["model-round1.pt"]
    rows = json.loads(reference["log.json"])
    assert [row["round"] for row in rows] == [0, 1]
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["recipe"] == TINY.to_json()
    assert set(manifest["rounds"]) == {"0", "1"}
    assert manifest["rounds"]["1"]["4"]["first_seed"] == TINY.game_seed(1, 4)
    assert manifest["rounds"]["0"]["3"]["states"] > 0
    (run,) = manifest["invocations"]
    assert set(run["cpu_seconds"]) == {"0", "1"} and run["torch"] == torch.__version__


def test_the_global_torch_generator_is_left_alone(tmp_path):
    torch.manual_seed(123)
    before = torch.get_rng_state()
    run_dagger(ONE_ROUND, tmp_path, log=None)
    assert torch.equal(torch.get_rng_state(), before)


def test_rerun_after_a_cut_gives_the_files_of_an_uninterrupted_run(reference, tmp_path):
    """What a kill can leave: a temporary file, a round's network missing, a damaged data
    file (an older writer), a log.json one round behind."""
    run_dagger(TINY, tmp_path, export=tmp_path / "exported.pt", log=None)
    (tmp_path / "model-round1.pt").unlink()
    (tmp_path / "exported.pt").unlink()
    (tmp_path / ".model-round1.pt.999999.x1y2z3.tmp").write_bytes(b"PK\x03\x04 partial")
    data = tmp_path / "data-round1.npz"
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    rows = json.loads(reference["log.json"])[:1]
    (tmp_path / "log.json").write_text(json.dumps(rows))
    run_dagger(TINY, tmp_path, export=tmp_path / "exported.pt", log=None)
    assert files(tmp_path) == reference
    assert not list(tmp_path.glob(".*.tmp"))
    text = (tmp_path / "log.txt").read_text()
    assert text.count("collecting it again") == 1 and "data-round1.npz" in text
    assert "network kept from model-round0.pt" in text


def test_kill_9_during_a_run_then_rerun_gives_identical_files(reference, tmp_path):
    out, export = tmp_path / "run", tmp_path / "exported.pt"
    argv = ["dagger", "--out", str(out), *TINY_ARGS, "--export", str(export)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "perimeter_defense.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "model-round0.pt").exists() and time.monotonic() < deadline:
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.005)
    finally:
        proc.kill()  # SIGKILL: no handler runs, whatever the run was writing
        proc.wait()
    assert not (out / "model-round1.pt").exists()
    assert cli.main(argv) == 0
    assert files(out) == {k: v for k, v in reference.items() if k != "exported.pt"}
    assert export.read_bytes() == reference["exported.pt"]


def test_resume_keeps_every_round_in_log_json(reference, tmp_path):
    run_dagger(TINY, tmp_path, log=None)
    (tmp_path / "model-round1.pt").unlink()  # killed while training round 1
    result = run_dagger(TINY, tmp_path, log=None)  # trains round 1 only
    rows = json.loads((tmp_path / "log.json").read_text())
    assert [row["round"] for row in rows] == [0, 1] == [row["round"] for row in result["rounds"]]
    assert rows[0]["history"] and set(rows[0]["states"]) == {"3", "4"}
    assert (tmp_path / "log.json").read_bytes() == reference["log.json"]


@pytest.fixture(scope="module")
def good_round() -> dict[int, dict[str, np.ndarray]]:
    return {
        n: collect(ExpertPolicy(), n, 1, seed=7, record_every=40, replan_every=10)
        for n, _ in TINY.sizes
    }


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda g: {}, "lacks"),
        (lambda g: {**g, 3: {**g[3], "label": g[3]["label"][:0]}}, "no state"),
        (lambda g: {**g, 3: {**g[3], "cand": np.full_like(g[3]["cand"], np.nan)}}, "non-finite"),
        (lambda g: {**g, 4: {**g[4], "label": g[4]["label"] + np.int8(40)}}, "outside"),
        (lambda g: {**g, 4: {**g[4], "nbr": g[4]["nbr"] + np.int16(9)}}, "outside"),
        (lambda g: {**g, 4: {**g[4], "cmask": g[4]["cmask"][..., :3]}}, "expected"),
        (lambda g: {k: v for k, v in g.items() if k != 4}, "lacks"),
    ],
)
def test_a_damaged_round_is_refused(good_round, damage, message, tmp_path):
    check_round(_flat(good_round), TINY, tmp_path / "x.npz")
    with pytest.raises(PerimeterDefenseError, match=message):
        check_round(_flat(damage(good_round)), TINY, tmp_path / "x.npz")


def _flat(groups: dict) -> dict[str, np.ndarray]:
    return {f"n{n}_{k}": v for n, g in groups.items() for k, v in g.items()}


def test_an_empty_round_file_is_collected_again_never_trained_on(reference, tmp_path):
    empty = round_bytes({})
    (tmp_path / "data-round0.npz").write_bytes(empty)
    (tmp_path / "data-round1.npz").write_bytes(b"")
    (tmp_path / "config.json").write_bytes(reference["config.json"])
    run_dagger(TINY, tmp_path, export=tmp_path / "exported.pt", log=None)
    assert files(tmp_path) == reference


def test_a_round_with_an_extra_member_is_collected_again_unread(reference, tmp_path, good_round):
    """An extra member (600 MiB of zeros, say) is refused from the archive's listing: the round
    is collected again without decompressing it."""
    import io
    import zipfile

    from perimeter_defense.learn.dagger import read_round

    buffer = io.BytesIO(round_bytes(good_round))
    with zipfile.ZipFile(buffer, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("zeros.npy", b"\0" * (8 << 20))
    path = tmp_path / "x.npz"
    path.write_bytes(buffer.getvalue())
    with pytest.raises(PerimeterDefenseError, match="'zeros.npy', which is not one of"):
        read_round(path, TINY)


def test_a_network_trained_on_other_data_is_trained_again(reference, tmp_path, good_round):
    """A round's network is kept only when it was trained on the data now on disk."""
    run_dagger(TINY, tmp_path, export=tmp_path / "exported.pt", log=None)
    (tmp_path / "data-round1.npz").write_bytes(round_bytes(good_round))  # valid, but other
    (tmp_path / "model-round0.pt").write_bytes(reference["model-round1.pt"])  # wrong round
    run_dagger(TINY, tmp_path, export=tmp_path / "exported.pt", log=None)
    text = (tmp_path / "log.txt").read_text()
    assert "model-round0.pt is not used" in text and "model-round1.pt is not used" in text
    assert files(tmp_path)["model-round0.pt"] == reference["model-round0.pt"]


def test_another_recipe_in_the_same_folder_is_refused(tmp_path):
    run_dagger(ONE_ROUND, tmp_path, log=None)
    with pytest.raises(PerimeterDefenseError, match="other settings .*epochs"):
        run_dagger(replace(ONE_ROUND, epochs=2), tmp_path, log=None)


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    with exclusive_lock(tmp_path / ".dagger.lock", "test"):
        with pytest.raises(PerimeterDefenseError, match="in use by another running command"):
            run_dagger(TINY, tmp_path, log=None)
    assert not (tmp_path / "config.json").exists()


def test_a_refused_run_leaves_no_folder(tmp_path):
    with pytest.raises(PerimeterDefenseError):
        run_dagger(DaggerConfig(hidden=100_000), tmp_path / "run", log=None)
    assert not (tmp_path / "run").exists()


def test_a_symlinked_log_txt_is_refused_and_never_followed(tmp_path):
    target = tmp_path / "elsewhere.txt"
    target.write_text("keep\n")
    out = tmp_path / "run"
    out.mkdir()
    os.symlink(target, out / "log.txt")
    with pytest.raises(PerimeterDefenseError, match="symbolic link"):
        run_dagger(TINY, out, log=None)
    assert target.read_text() == "keep\n"
    assert not (out / "data-round0.npz").exists()


# -- the shipped recipe ---------------------------------------------------------------------

RECIPE = Path(dagger.__file__).parents[1] / "pretrained" / "gnn.toml"


def _recipe_config(*extra: str) -> DaggerConfig:
    from perimeter_defense.cli.dagger import dagger_config

    argv = ["dagger", "--config", str(RECIPE), "--out", "unused", *extra]
    return dagger_config(cli._parse(cli.build_parser(), argv))


def test_the_shipped_gnn_comes_from_the_shipped_recipe():
    """gnn.pt records the checksum of the recipe it was trained by: that of gnn.toml."""
    import hashlib

    from perimeter_defense.learn.coordination import load_coord
    from perimeter_defense.learn.paths import default_checkpoint

    record = {"format": dagger.RUN_FORMAT, "dagger_config": _recipe_config().to_json()}
    want = hashlib.sha256(dagger._json_bytes(record)).hexdigest()
    _, meta = load_coord(default_checkpoint("gnn"))
    assert meta["config_sha256"] == want
    assert meta["round"] == _recipe_config().rounds


def test_a_tiny_run_of_the_shipped_recipe_is_deterministic(tmp_path):
    """The recipe's command with its sizes cut down, run twice: the same files."""
    tiny = ("--rounds", "1", "--sizes", "3:1,6:1:50", "--epochs", "1", "--epochs-last", "1")
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        argv = ["dagger", "--config", str(RECIPE), "--out", str(out), *tiny]
        assert cli.main(argv) == 0
        outs.append(files(out))
    assert outs[0] == outs[1] and "model-round1.pt" in outs[0]
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    command = manifest["invocations"][0]["command"]
    assert command.startswith("perimeter-defense dagger --config ") and "--rounds 1" in command


def test_sampled_rollouts_play_the_sampled_policy_and_an_argmax_recipe_keeps_its_json(tmp_path):
    assert "rollout_temperature" not in TINY.to_json()  # older runs resume unchanged
    sampled = replace(TINY, rollout_temperature=0.25)
    assert sampled.to_json()["rollout_temperature"] == 0.25
    run_dagger(sampled, tmp_path, log=None)
    other = {k: v for k, v in files(tmp_path).items() if k.startswith("data-round1")}
    argmax = tmp_path / "argmax"
    run_dagger(TINY, argmax, log=None)
    # the same expert games in round 0, the network's own games played another way after it
    assert files(argmax)["data-round0.npz"] == files(tmp_path)["data-round0.npz"]
    assert other != {k: v for k, v in files(argmax).items() if k.startswith("data-round1")}
    with pytest.raises(PerimeterDefenseError, match="rollout_temperature"):
        replace(TINY, rollout_temperature=-1.0)
