"""Fuzzed config files and dataset manifests (hypothesis): each is read correctly or refused
in one line of the project's error, never a traceback of another type."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perimeter_defense.cli import build_parser
from perimeter_defense.cli.config import config_defaults
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.shards import check_complete, read_manifest

JSON_LEAVES = (
    st.none()
    | st.booleans()
    | st.integers(-(10**12), 10**12)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
JSON_VALUES = st.recursive(
    JSON_LEAVES,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
DAGGER_KEYS = [
    "rounds", "sizes", "record-every", "epochs", "epochs_later", "lr", "hidden", "sigma",
    "expert-sees", "lengths", "keep-bonus", "warm-start", "no-messages", "seed", "preset",
    "team-size", "bogus",
]  # fmt: skip
SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _one_line(exc: Exception) -> None:
    assert "\n" not in str(exc) and len(str(exc)) < 700, str(exc)


@SETTINGS
@given(table=st.dictionaries(st.sampled_from(DAGGER_KEYS), JSON_VALUES, max_size=5))
def test_fuzzed_dagger_config_files(table, tmp_path):
    path = tmp_path / "recipe.json"
    try:
        path.write_text(json.dumps(table))
    except ValueError:
        return  # not representable as JSON text
    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    dagger = sub.choices["dagger"]
    try:
        config_defaults(dagger, "dagger", str(path))
    except PerimeterDefenseError as exc:
        _one_line(exc)


PART = {
    "config": {
        "samples": 10, "shard_size": 10, "team_size": 4, "n_intruder_features": 10,
        "n_defender_features": 3, "communication_range": 1.0,
    },
    "shards": {"0": {"file": "initial-n4-00000.npz", "sha256": "0" * 64}},
    "complete": True,
}  # fmt: skip


@SETTINGS
@given(
    change=st.sampled_from(["format", "parts", "config", "shards", "complete", "file", "samples"]),
    value=JSON_VALUES,
)
def test_fuzzed_manifests(change, value, tmp_path):
    manifest = {"format": "perimeter-defense-demonstrations/1", "parts": {"initial-n4": dict(PART)}}
    part = json.loads(json.dumps(PART))
    if change in ("format", "parts"):
        manifest[change] = value
    elif change == "file":
        part["shards"]["0"]["file"] = value
    elif change == "samples":
        part["config"]["samples"] = value
    else:
        part[change] = value
    if isinstance(manifest.get("parts"), dict):
        manifest["parts"] = {"initial-n4": part}
    try:
        text = json.dumps(manifest)
    except ValueError:
        return
    (tmp_path / "manifest.json").write_text(text)
    try:
        read = read_manifest(tmp_path)
        check_complete(tmp_path, read)
    except PerimeterDefenseError as exc:
        _one_line(exc)
