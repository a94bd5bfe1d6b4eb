"""Safe file input and output: atomic writes, folder locks, bounded reads.

Every writer goes to a temporary file in the destination folder, fsyncs it and renames it into
place, which is atomic on POSIX file systems, so a crash never leaves a half-written file. A
temporary is named after its target and the process writing it (``.<name>.<pid>.<random>.tmp``)
and removed on any exception; one that a killed process left behind is removed by the next
write of the same target. Append-only logs are opened without following symbolic links.
Folders that two processes could share are guarded by advisory locks (``fcntl.flock``): the
lock goes away with the process that held it, even when it is killed. Input files are read only
when they are regular files (checked on the open descriptor, so a FIFO cannot block the open),
and never past a size bound; archives (``.npz``, checkpoints) are checked member by member from
their headers before anything is decompressed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import fnmatch
import hashlib
import io
import json
import math
import os
import stat
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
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
_TMP_SUFFIX = ".tmp"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is fsynced and renamed to ``path``.

    The temporary is removed on any exception. An error of the file system (a full disk, say)
    is re-raised as an :class:`OSError` naming ``path``, not the temporary.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, [path.name], only_dead=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.{os.getpid()}.", suffix=_TMP_SUFFIX, dir=path.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates the file 0600; give it the permissions a plain open() would
        os.chmod(tmp, 0o666 & ~_umask())
        _fsync(tmp, os.O_RDONLY)
        os.replace(tmp, path)
        _fsync(path.parent, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if exc.filename in (None, tmp):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _fsync(path: str | os.PathLike, flags: int) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _temporary_owner(name: str, names: set[str]) -> tuple[bool, int | None]:
    """Whether ``name`` is a temporary of one of ``names``, and the process that wrote it
    (``None`` for the ``.<name>.<random>.tmp`` temporaries of earlier releases)."""
    if not (name.startswith(".") and name.endswith(_TMP_SUFFIX)):
        return False, None
    head = name[1 : -len(_TMP_SUFFIX)].rpartition(".")[0]
    target, _, pid = head.rpartition(".")
    if target in names and pid.isdigit():
        return True, int(pid)
    return head in names, None


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_temporaries(
    folder: str | os.PathLike, names: Iterable[str], only_dead: bool = False
) -> list[Path]:
    """Delete what interrupted atomic writes of ``names`` left in ``folder``; returns the paths.

    :func:`atomic_path` removes its temporary file on any exception, but a killed process
    cannot, so a rerun calls this before writing again. Only the temporaries of the given file
    names go: another command's output is left alone. With ``only_dead``, only temporaries whose
    writing process no longer runs go (what :func:`atomic_path` itself does before each write);
    without it, every temporary of ``names`` goes (for a caller holding the folder's lock).
    """
    folder = Path(folder)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    names = set(names)
    removed = []
    for entry in entries:
        ours, pid = _temporary_owner(entry.name, names)
        if not ours or (only_dead and (pid is None or _process_alive(pid))):
            continue
        with contextlib.suppress(FileNotFoundError, PermissionError):
            os.unlink(entry.path)
            removed.append(Path(entry.path))
    return removed


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike, what: str) -> Iterator[None]:
    """Hold an exclusive lock on the file ``path`` for the block, or refuse at once.

    Raises:
        PerimeterDefenseError: another process holds the lock; ``what`` names what it guards.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _open_lock_file(path)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise PerimeterDefenseError(
                f"{what} is in use by another running command (lock {str(path)!r}); "
                "wait for it to finish or choose another folder"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _open_lock_file(path: Path) -> int:
    """A descriptor of the lock file ``path``, created if missing; never through a symbolic
    link (a link would create or lock a file outside the folder), only a regular file."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as exc:
        if path.is_symlink():
            raise PerimeterDefenseError(
                f"lock {str(path)!r} is a symbolic link; remove it (locks are never followed)"
            ) from None
        raise PerimeterDefenseError(f"cannot open lock {str(path)!r}: {exc.strerror}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise PerimeterDefenseError(f"lock {str(path)!r} is not a regular file; remove it")
    return fd


@contextlib.contextmanager
def run_folder_lock(folder: Path, name: str) -> Iterator[None]:
    """Hold the lock ``folder / name`` of a run for the block, or refuse at once.

    A run refused inside the block (bad recipe, unusable files) in a folder it created itself
    leaves no folder behind; a run refused because another one holds the lock touches nothing,
    the holder's lock file least of all.
    """
    fresh = not folder.exists()
    with exclusive_lock(folder / name, f"run folder {str(folder)!r}"):
        try:
            yield
        except PerimeterDefenseError:
            if fresh:  # we hold the lock: nobody else uses the folder now
                with contextlib.suppress(OSError):
                    if [p.name for p in folder.iterdir()] == [name]:
                        (folder / name).unlink()
                        folder.rmdir()
            raise


@contextlib.contextmanager
def waiting_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` for a short read-modify-write, waiting for it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _open_lock_file(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------------------
# output folders: another run's results are replaced only when the user asks


def check_run_folder(
    folder: str | os.PathLike,
    outputs: Iterable[str],
    record: str,
    settings: Callable[[Any], Any],
    wanted: Any,
    what: str,
    overwrite: bool = False,
) -> None:
    """Refuse, before any work, a run folder that holds another run's results; with
    ``overwrite``, remove those results instead, so that the folder never mixes two runs.

    ``outputs``: the names (``fnmatch`` patterns) of the files the run writes into ``folder``;
    ``record``: the one of them that names the run's settings, which ``settings`` picks out of
    its JSON (``None``: a record of another kind of run) to compare with ``wanted``; ``what``:
    the run in words (``"sweep"``). A folder holding none of the outputs, or a record of the
    same settings (the same run, resumed), is left as it is.
    """
    folder = Path(folder)
    held = held_outputs(folder, outputs)
    if not held:
        return
    if record in held:
        reason = _other_settings(folder / record, settings, wanted, what)
    else:
        reason = f"without the {record} that would name its settings"
    if reason is None:
        return
    if overwrite:
        for name in held:
            (folder / name).unlink()
        return
    raise other_run_error(folder, ", ".join(held), reason)


def held_outputs(folder: Path, outputs: Iterable[str]) -> list[str]:
    """The names in ``folder`` that match one of the patterns ``outputs``, sorted."""
    patterns = list(outputs)
    try:
        names = [entry.name for entry in os.scandir(folder)]
    except (FileNotFoundError, NotADirectoryError):
        return []
    return sorted(n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns))


def _other_settings(
    path: Path, settings: Callable[[Any], Any], wanted: Any, what: str
) -> str | None:
    """Why the record at ``path`` is not one of ``wanted``'s settings; None when it is."""
    try:
        stored = settings(read_json(path, f"{what} record"))
    except PerimeterDefenseError as exc:
        return f"whose {path.name} cannot be read ({exc})"
    if stored is None:
        return f"of another kind of run ({path.name} is not a {what}'s record)"
    wanted = json.loads(json.dumps(wanted, default=str))  # tuples as lists, as read back
    if stored == wanted:
        return None
    keys = _changed_keys(stored, wanted) if isinstance(stored, dict) else []
    return f"of a {what} with other settings" + (f" ({shorten(', '.join(keys))})" if keys else "")


def _changed_keys(old: dict, new: dict, prefix: str = "") -> list[str]:
    """The dotted keys at which two JSON objects differ (``evaluation.trials``)."""
    keys: list[str] = []
    for key in sorted(set(old) | set(new), key=str):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            keys += _changed_keys(a, b, f"{prefix}{key}.")
        else:
            keys.append(f"{prefix}{key}")
    return keys


def other_run_error(folder: str | os.PathLike, holds: str, reason: str) -> PerimeterDefenseError:
    """The one refusal of a folder holding another run's results (``holds``, ``reason``)."""
    return PerimeterDefenseError(
        f"{shorten(str(folder), 200)!r} holds {shorten(holds, 200)} {reason}; use another"
        " folder, the same settings to resume, or --overwrite to replace it"
    )


def check_not_a_run_file(
    path: str | os.PathLike, folder: str | os.PathLike, outputs: Iterable[str], option: str
) -> None:
    """Refuse an extra output (``--export``) that is one of the files the run writes into its
    own folder (compared after resolving links): the run would replace it, or it the run's."""
    target = Path(path).resolve()
    ours = any(fnmatch.fnmatchcase(target.name, p) for p in outputs)
    if ours and target.parent == Path(folder).resolve():
        raise PerimeterDefenseError(
            f"{option} {shorten(str(path), 200)!r} is {target.name} of the run folder "
            f"{shorten(str(folder), 200)!r}, which the run writes itself; export to a file"
            " of another name or folder"
        )


# ----------------------------------------------------------------------------------------
# logs: appended in place, never through a symbolic link


def open_log(path: str | os.PathLike, what: str, flags: int) -> int:
    """A descriptor of the regular file ``path`` opened with ``flags`` (``os.O_*``), never
    through a symbolic link and never blocking on a FIFO.

    Raises:
        PerimeterDefenseError: ``path`` is a symbolic link or not a regular file.
    """
    path = Path(path)
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise PerimeterDefenseError(
                f"{what} {str(path)!r} is a symbolic link; it is written in place, never"
                " through a link"
            ) from None
        if exc.errno == errno.ENXIO:  # a FIFO without a reader
            raise PerimeterDefenseError(f"{what} {str(path)!r} is not a regular file") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise PerimeterDefenseError(f"{what} {str(path)!r} is not a regular file")
    os.set_blocking(fd, True)
    return fd


def append_durably(path: str | os.PathLike, what: str, text: str) -> None:
    """Append ``text`` to the log ``path`` (created if missing), flushed and fsynced."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = open_log(path, what, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    try:
        data = text.encode("utf-8")
        while data:
            data = data[os.write(fd, data) :]
        os.fsync(fd)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------------------
# bounded reads of regular files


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


# ----------------------------------------------------------------------------------------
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
