"""Bounded reads of the files a user gives: regular files only, never past a size bound.

Input files are read only when they are regular files (checked on the open descriptor, so a
FIFO cannot block the open), and never past a size bound; JSON objects with a key given twice
are refused; archives (``.npz``, checkpoints) are checked member by member from their headers
before anything is decompressed. Writes, locks and run folders are in :mod:`.io`.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import zipfile
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError

#: Largest input file read (scenario, manifest, configuration, results): 256 MiB.
MAX_INPUT_BYTES = 256 << 20
#: Most bytes the members of an archive may hold once decompressed, all members together.
MAX_ARCHIVE_BYTES = 256 << 20
#: Most members of an archive (each one's directory entry is kept in memory).
MAX_ARCHIVE_MEMBERS = 4096
#: Zip compression methods read: stored and deflate, whose output is bounded by the header.
_ZIP_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)


def _open_regular(path: Path, what: str) -> int:
    try:
        # O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise PerimeterDefenseError(f"{what} {str(path)!r} does not exist") from None
    except OSError as exc:
        raise PerimeterDefenseError(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise PerimeterDefenseError(f"{what} {str(path)!r} is not a regular file")
    os.set_blocking(fd, True)
    return fd


def read_input_bytes(path: str | os.PathLike, what: str, limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular input file of at most ``limit`` bytes.

    Raises:
        PerimeterDefenseError: missing, not a regular file (a folder, FIFO, device), or larger
            than ``limit``.
    """
    path = Path(path)
    fd = _open_regular(path, what)
    with open(fd, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size > limit:
            raise PerimeterDefenseError(
                f"{what} {str(path)!r} is {size:,} bytes; the limit is {limit:,}"
            )
        data = f.read(limit + 1)
    if len(data) > limit:
        raise PerimeterDefenseError(f"{what} {str(path)!r} is larger than {limit:,} bytes")
    return data


def read_input_text(path: str | os.PathLike, what: str, limit: int = MAX_INPUT_BYTES) -> str:
    """:func:`read_input_bytes` decoded as UTF-8 (a one-line error if it is not text)."""
    try:
        return read_input_bytes(path, what, limit).decode("utf-8")
    except UnicodeDecodeError:
        raise PerimeterDefenseError(f"{what} {str(path)!r} is not UTF-8 text") from None


class DuplicateKeyError(PerimeterDefenseError):
    """A JSON object that gives one key twice (raised by :func:`unique_keys`)."""

    def __init__(self, key: str) -> None:
        super().__init__(f"the key {shorten(key)!r} is given twice in one object")
        self.key = key


def unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``object_pairs_hook`` of every JSON read: ``json`` keeps the last of a key given twice
    in silence, so which value was meant is a guess; refuse it instead."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKeyError(key)
        out[key] = value
    return out


def read_json(path: str | os.PathLike, what: str, limit: int = MAX_INPUT_BYTES) -> Any:
    """The JSON value of the file ``path``: bounded in size like :func:`read_input_text`,
    and a one-line error for text that is not JSON, nests too deeply to parse, or gives a
    key twice in one object."""
    text = read_input_text(path, what, limit)
    try:
        return json.loads(text, object_pairs_hook=unique_keys)
    except json.JSONDecodeError as exc:
        raise PerimeterDefenseError(f"{what} {str(path)!r} is not valid JSON: {exc.msg}") from None
    except RecursionError:
        raise PerimeterDefenseError(f"{what} {str(path)!r} is nested too deeply") from None
    except DuplicateKeyError as exc:
        raise PerimeterDefenseError(f"{what} {str(path)!r}: {exc}") from None


# archives: sizes checked from the headers before anything is decompressed


def check_archive(
    data: bytes, what: str, path: str | os.PathLike, limit: int = MAX_ARCHIVE_BYTES
) -> list[zipfile.ZipInfo]:
    """The members of the zip archive ``data`` once their declared sizes are checked.

    Every member must be stored or deflated (whose decompressed output never exceeds the size
    its header declares), and the declared sizes must add up to at most ``limit`` bytes.

    Raises:
        PerimeterDefenseError: not a zip archive, too many members, another compression
            method, or more than ``limit`` bytes once decompressed.
    """
    where = f"{what} {str(path)!r}"
    # an upper bound on the members, counted before zipfile builds an entry for each
    if data.count(b"PK\x01\x02") > MAX_ARCHIVE_MEMBERS:
        raise PerimeterDefenseError(f"{where} has over {MAX_ARCHIVE_MEMBERS:,} members")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = archive.infolist()
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
        raise PerimeterDefenseError(f"{where} is not a zip archive ({_reason(exc)})") from None
    total = 0
    for info in members:
        if info.compress_type not in _ZIP_METHODS:
            raise PerimeterDefenseError(
                f"{where}: member {shorten(info.filename)!r} uses compression method"
                f" {info.compress_type}; only stored and deflate are read"
            )
        total += info.file_size
        if total > limit:
            raise PerimeterDefenseError(
                f"{where} would decompress to over {limit:,} bytes (member"
                f" {shorten(info.filename)!r} alone declares {info.file_size:,}); refused"
                " before decompressing"
            )
    return members


def read_npz(
    path: str | os.PathLike,
    what: str,
    limit: int = MAX_INPUT_BYTES,
    decompressed_limit: int = MAX_ARCHIVE_BYTES,
) -> dict[str, np.ndarray]:
    """The arrays of a regular ``.npz`` file, read without pickles and within bounds.

    The file holds at most ``limit`` bytes; its members' declared sizes add up to at most
    ``decompressed_limit``; each member's ``.npy`` header (shape and dtype) must describe
    exactly the bytes the member holds, checked before the array is allocated.

    Raises:
        PerimeterDefenseError: any of these bounds, or a damaged archive, in one line.
    """
    return npz_arrays(read_input_bytes(path, what, limit), what, path, decompressed_limit)


def npz_arrays(
    data: bytes,
    what: str,
    path: str | os.PathLike,
    decompressed_limit: int = MAX_ARCHIVE_BYTES,
    expected: Iterable[str] | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz`` bytes ``data`` read from ``path``, checked as
    :func:`read_npz` checks them (for a caller that also needs the bytes, to hash them).

    ``expected``: the only array names the file may hold; any other member is refused from
    the archive's listing, before anything is decompressed."""
    where = f"{what} {str(path)!r}"
    members = check_archive(data, what, path, decompressed_limit)
    if expected is not None:
        allowed = {f"{name}.npy" for name in expected}
        extra = sorted(info.filename for info in members if info.filename not in allowed)
        if extra:
            raise PerimeterDefenseError(
                f"{where} holds {shorten(extra[0])!r}, which is not one of its arrays"
            )
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            for info in members:
                key = info.filename.removesuffix(".npy")
                if key == info.filename or key in arrays:
                    raise PerimeterDefenseError(
                        f"{where}: member {shorten(info.filename)!r} is not one .npy array"
                    )
                with archive.open(info) as f:
                    _check_npy_header(f, info, where)
                with archive.open(info) as f:
                    arrays[key] = np.lib.format.read_array(f, allow_pickle=False)
    except PerimeterDefenseError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
        raise PerimeterDefenseError(f"{where} is damaged ({_reason(exc)})") from None
    return arrays


def _check_npy_header(f: IO[bytes], info: zipfile.ZipInfo, where: str) -> None:
    member = f"{where}: member {shorten(info.filename)!r}"
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except ValueError as exc:
        raise PerimeterDefenseError(f"{member} is not a .npy array ({_reason(exc)})") from None
    if dtype.hasobject:
        raise PerimeterDefenseError(f"{member} holds Python objects, which are never read")
    if any(d < 0 for d in shape):
        raise PerimeterDefenseError(f"{member} declares the shape {shape}")
    declared = math.prod(shape) * dtype.itemsize
    held = info.file_size - f.tell()
    if declared != held:
        raise PerimeterDefenseError(
            f"{member} declares a {shape} {dtype} array of {declared:,} bytes but holds"
            f" {held:,}; refused before allocating it"
        )


def _reason(exc: BaseException) -> str:
    return shorten(" ".join(str(exc).split()) or type(exc).__name__)


def shorten(text: object, limit: int = 80) -> str:
    """``text`` as a string of at most ``limit`` characters, cut with an ellipsis: what a
    message shows of a value that may be huge."""
    text = str(text)
    return text if len(text) <= limit else text[: limit - 1] + "…"
