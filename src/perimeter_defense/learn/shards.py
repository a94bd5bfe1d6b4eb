"""The demonstration dataset on disk: a folder of shards ``<part>-<index>.npz`` and a
``manifest.json`` (the configuration of each part, its seed, counts and the sha256 of every
shard), written by :func:`perimeter_defense.learn.datagen.generate` and read here.

Every read is checked before it is trusted: the manifest's entries, each shard's size, checksum,
members, shapes and values against its part's configuration, and links that lead out of the
folder.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import (
    atomic_write_text,
    held_outputs,
    remove_stale_temporaries,
    waiting_lock,
)
from perimeter_defense.reading import npz_arrays, read_input_bytes, read_json, shorten

MANIFEST = "manifest.json"
FORMAT = "perimeter-defense-demonstrations/1"
SPLITS = ("train", "val", "test")


def shard_name(part: str, index: int) -> str:
    return f"{part}-{index:05d}.npz"


def read_manifest(folder: str | os.PathLike) -> dict:
    """The manifest of a dataset folder (an empty one if there is none yet).

    Raises:
        PerimeterDefenseError: the manifest is not one this package writes, or a shard entry
            names anything but a plain file name inside the folder (no ``..``, no path).
    """
    path = Path(folder) / MANIFEST
    if not path.exists():
        return {"format": FORMAT, "parts": {}}
    data = read_json(path, "manifest")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise PerimeterDefenseError(f"{str(path)!r} is not a demonstration manifest ({FORMAT})")
    parts = data.get("parts")
    if not isinstance(parts, dict):
        raise PerimeterDefenseError(f"{str(path)!r}: 'parts' must be an object of dataset parts")
    for name, part in parts.items():
        if (
            not isinstance(part, dict)
            or not isinstance(part.get("config"), dict)
            or not isinstance(part.get("shards"), dict)
            or not all(
                isinstance(e, dict) and isinstance(e.get("file"), str) and "sha256" in e
                for e in part["shards"].values()
            )
        ):
            raise PerimeterDefenseError(
                f"{str(path)!r}: part {name!r} must hold a config and an object of shards"
            )
        if not isinstance(part.get("complete", True), bool):
            raise PerimeterDefenseError(
                f"{str(path)!r}: 'complete' of part {name!r} must be a bool"
            )
        for count in ("samples", "shard_size"):  # they give the shards a complete part lists
            value = part["config"].get(count)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PerimeterDefenseError(
                    f"{str(path)!r}: part {name!r} has {count} = {shorten(repr(value))} in its"
                    " config; expected a positive integer"
                )
        for entry in part["shards"].values():
            file = entry["file"]
            if not file.endswith(".npz") or "/" in file or "\\" in file or "\0" in file:
                raise PerimeterDefenseError(
                    f"{str(path)!r}: part {name!r} names the shard {file[:80]!r}; a shard is a"
                    " plain file name inside the dataset folder"
                )
    return data


#: Every array a shard holds: those training reads, and the raw states (kept so a shard can
#: be re-labelled or drawn). Any other member of a shard file is refused unread.
SHARD_MEMBERS = (
    "intruders",
    "candidate_mask",
    "neighbours",
    "neighbour_mask",
    "neighbour_index",
    "alive",
    "label",
    "status",
    "defenders",
    "intruders_state",
    "intruder_alive",
    "radius",
    "split",
)

#: Shard arrays training reads: name -> (dtype kind, shape in terms of S, N, F_A, F_D).
_SHARD_ARRAYS = {
    "intruders": ("f", ("S", "N", "F_A", 4)),
    "candidate_mask": ("b", ("S", "N", "F_A")),
    "neighbours": ("f", ("S", "N", "F_D", 3)),
    "neighbour_mask": ("b", ("S", "N", "F_D")),
    "neighbour_index": ("i", ("S", "N", "F_D")),
    "alive": ("b", ("S", "N")),
    "label": ("i", ("S", "N")),
    "split": ("i", ("S",)),
}


def check_shard(arrays: dict[str, np.ndarray], config: dict, where: str) -> None:
    """Raise unless a shard's arrays are what its part's ``config`` (a manifest entry) says:
    every array present with its shape for the part's team size and perception, finite
    features, labels among the candidate slots, neighbours among the team, known splits.

    Raises:
        PerimeterDefenseError: naming the shard and the first array that is wrong.
    """
    sizes: dict[str, int] = {}
    for key, name in (
        ("N", "team_size"),
        ("F_A", "n_intruder_features"),
        ("F_D", "n_defender_features"),
    ):
        value = config.get(name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise PerimeterDefenseError(f"the part of {where} has no valid {name} in its config")
        sizes[key] = value
    if "label" not in arrays or arrays["label"].ndim < 1:
        raise PerimeterDefenseError(f"{where} lacks the array 'label'")
    sizes["S"] = int(arrays["label"].shape[0])
    for name, (kind, dims) in _SHARD_ARRAYS.items():
        if name not in arrays:
            raise PerimeterDefenseError(f"{where} lacks the array {name!r}")
        a = arrays[name]
        shape = tuple(sizes[d] if isinstance(d, str) else d for d in dims)
        if a.shape != shape or a.dtype.kind != kind:
            raise PerimeterDefenseError(
                f"{where}: {name} is {a.dtype}{list(a.shape)}, expected {list(shape)} of kind"
                f" {kind!r} for team size {sizes['N']}, N_A^f {sizes['F_A']}, N_D^f {sizes['F_D']}"
            )
    for name in ("intruders", "neighbours"):
        if not np.isfinite(arrays[name]).all():
            raise PerimeterDefenseError(f"{where}: {name} holds NaN or infinite values")
    label = arrays["label"]
    if ((label < -1) | (label >= sizes["F_A"])).any():
        raise PerimeterDefenseError(
            f"{where}: label holds values outside [-1, {sizes['F_A'] - 1}] (candidate slots)"
        )
    index, mask = arrays["neighbour_index"], arrays["neighbour_mask"]
    if ((index[mask] < 0) | (index[mask] >= sizes["N"])).any():
        raise PerimeterDefenseError(f"{where}: neighbour_index names defenders outside the team")
    if not np.isin(arrays["split"], (0, 1, 2)).all():
        raise PerimeterDefenseError(f"{where}: split holds values other than 0, 1, 2")


def update_manifest(folder: Path, name: str, part: dict) -> None:
    """Merge part ``name`` into the manifest on disk, under a short lock (several parts may
    be written into one folder at once)."""
    with waiting_lock(folder / ".manifest.lock"):
        remove_stale_temporaries(folder, [MANIFEST])
        manifest = read_manifest(folder)
        manifest["parts"][name] = part
        atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=1) + "\n")


def drop_part(folder: Path, name: str) -> None:
    """Remove part ``name`` of a dataset: its manifest entry, then its shards (an entry always
    names a complete file)."""
    with waiting_lock(folder / ".manifest.lock"):
        remove_stale_temporaries(folder, [MANIFEST])
        manifest = read_manifest(folder)
        manifest["parts"].pop(name, None)
        atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    for shard in held_outputs(folder, [f"{name}-[0-9]*.npz"]):
        (folder / shard).unlink()


def check_folder(folder: str | os.PathLike) -> Path:
    """``folder`` as a path, once it is known to be a dataset folder with a manifest.

    Raises:
        PerimeterDefenseError: it does not exist, is not a folder, or holds no manifest.
    """
    folder = Path(folder)
    if not folder.exists():
        raise PerimeterDefenseError(f"dataset folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise PerimeterDefenseError(f"dataset {str(folder)!r} is not a folder")
    if not (folder / MANIFEST).exists():
        raise PerimeterDefenseError(f"{str(folder)!r} holds no {MANIFEST}; run generate first")
    return folder


def incomplete_parts(manifest: dict) -> list[str]:
    """Parts of a manifest whose generation has not finished: ``"complete": false``, or fewer
    (or more) shards listed than its ``samples`` and ``shard_size`` make."""
    return [
        name
        for name, part in manifest["parts"].items()
        if part.get("complete") is False
        or _expected_shards(part) not in (None, len(part["shards"]))
    ]


def _expected_shards(part: dict) -> int | None:
    config = part["config"]
    samples, size = config.get("samples"), config.get("shard_size")
    if not (isinstance(samples, int) and isinstance(size, int)) or size < 1:
        return None
    return -(-samples // size)


def check_complete(folder: str | os.PathLike, manifest: dict) -> None:
    """Refuse a dataset with a part that ``generate`` has not finished writing."""
    todo = incomplete_parts(manifest)
    if todo:
        part = manifest["parts"][todo[0]]
        expected = _expected_shards(part)
        want = "?" if expected is None else str(expected)
        raise PerimeterDefenseError(
            f"part {todo[0]!r} of {str(folder)!r} is incomplete ({len(part['shards'])} of {want}"
            " shards); rerun its generate command to finish it, or pass --allow-incomplete"
        )


#: Largest shard file read, and most bytes its arrays may take decompressed (the default 2000
#: states of N = 10 are about 5 MB): the archive limit of every ``.npz`` the package reads.
MAX_SHARD_BYTES = 256 << 20


def _shard_path(folder: Path, file: str, part: str) -> Path:
    """The shard ``file`` of ``folder``, refused when it is a link that leads out of it."""
    path = folder / file
    if path.is_symlink():
        target = path.resolve()
        if not target.is_relative_to(folder.resolve()):
            raise PerimeterDefenseError(
                f"shard {str(path)!r} of part {part!r} links outside the dataset folder"
            )
    return path


def load_split(
    folder: str | os.PathLike, split: str, verify: bool = True, allow_incomplete: bool = False
) -> list[dict]:
    """The arrays of every shard of a dataset, restricted to one split.

    Every shard is read only when it is a regular file inside the folder, within
    :data:`MAX_SHARD_BYTES`, with its manifest checksum (``verify``), and checked by
    :func:`check_shard` against its part's configuration.

    Args:
        allow_incomplete: also read parts that ``generate`` has not finished.

    Raises:
        PerimeterDefenseError: missing folder, manifest or shard, a checksum mismatch, an
            unfinished part, or a shard whose arrays disagree with its part.
    """
    if split not in SPLITS:
        raise PerimeterDefenseError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    folder = check_folder(folder)
    manifest = read_manifest(folder)
    if not allow_incomplete:
        check_complete(folder, manifest)
    code = SPLITS.index(split)
    out = []
    seen: set[str] = set()
    for name, part in manifest["parts"].items():
        for entry in part["shards"].values():
            if entry["file"] in seen:  # one shard under two entries would count twice
                raise PerimeterDefenseError(
                    f"the manifest of {str(folder)!r} lists the shard {entry['file']!r} twice"
                )
            seen.add(entry["file"])
            path = _shard_path(folder, entry["file"], name)
            if not path.exists():
                raise PerimeterDefenseError(f"shard {str(path)!r} of part {name!r} is missing")
            raw = read_input_bytes(path, "shard", MAX_SHARD_BYTES)
            if verify and hashlib.sha256(raw).hexdigest() != entry["sha256"]:
                raise PerimeterDefenseError(f"shard {str(path)!r} does not match its checksum")
            arrays = npz_arrays(raw, "shard", path, MAX_SHARD_BYTES, expected=SHARD_MEMBERS)
            check_shard(arrays, part["config"], f"shard {str(path)!r} of part {name!r}")
            keep = arrays["split"] == code
            out.append(
                {
                    k: (v[keep] if v.ndim and v.shape[0] == keep.shape[0] else v)
                    for k, v in arrays.items()
                }
            )
    return out
