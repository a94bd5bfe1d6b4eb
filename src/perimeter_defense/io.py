"""Safe file output: atomic writes, folder locks, run folders (bounded reads: :mod:`.reading`).

Every writer goes to a temporary file in the destination folder, fsyncs it and renames it into
place, which is atomic on POSIX file systems, so a crash never leaves a half-written file. A
temporary is named after its target and the process writing it (``.<name>.<pid>.<random>.tmp``)
and removed on any exception; one that a killed process left behind is removed by the next
write of the same target. Append-only logs are opened without following symbolic links.
Folders that two processes could share are guarded by advisory locks (``fcntl.flock``): the
lock goes away with the process that held it, even when it is killed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import fnmatch
import hashlib
import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.reading import read_json, shorten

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
