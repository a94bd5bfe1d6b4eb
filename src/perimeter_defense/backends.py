"""Where independent jobs run: in this process, a local process pool, or Ray.

The long commands hand their work to :func:`execute` as a pure top-level function and a list of
its arguments: ``evaluate`` plays one game per item, ``generate`` builds one shard per item.
Each value comes back to the calling process, which alone writes the outputs, so a job gives the
same result wherever it ran and a Ray cluster needs no file system shared with this machine.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from perimeter_defense.errors import PerimeterDefenseError

#: Backends that run the jobs.
BACKENDS = ("local", "ray")
#: Most worker processes (``--workers``): each is a process with its own interpreter and
#: game state, and the estimate printed before a sweep counts their memory.
MAX_WORKERS = 1024
RAY_INSTALL_HINT = 'Ray is not installed; install it with: pip install "perimeter-defense[ray]"'


def check_backend(backend: str, workers: int | None = None, address: str | None = None) -> None:
    """Raise, naming the bad option, unless the backend options fit together.

    Called before any work starts; for ``ray`` it also checks that Ray can be imported.
    """
    if backend not in BACKENDS:
        raise PerimeterDefenseError(
            f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}"
        )
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise PerimeterDefenseError(f"workers must lie in [1, {MAX_WORKERS:,}]; got {workers!r}")
    if address is not None and backend != "ray":
        raise PerimeterDefenseError("--address joins a Ray cluster; it needs --backend ray")
    if backend == "ray":
        import_ray()


def import_ray():
    """The ``ray`` module, or an error that says how to install it."""
    try:
        import ray
    except ImportError:
        raise PerimeterDefenseError(RAY_INSTALL_HINT) from None
    return ray


def execute(
    function: Callable[[Any], Any],
    items: Sequence[Any],
    on_result: Callable[[int, Any], None],
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> None:
    """Run ``function`` on every item, calling ``on_result(index, value)`` as each one finishes.

    Items are submitted in the order given (put the biggest first). ``on_result`` runs in the
    calling process, one call at a time.

    Args:
        function: a picklable top-level function.
        items: its arguments.
        on_result: called with the item's index and the function's value.
        backend: ``local`` (a process pool; serial in this process when ``workers`` is 1) or
            ``ray`` (``ray.remote`` tasks on the cluster at ``address``, or a local Ray).
        workers: processes (local) or CPUs of a local Ray; default every core.
        address: Ray cluster to join (``ray`` only).
    """
    check_backend(backend, workers, address)
    if not items:
        return
    if backend == "ray":
        _execute_ray(function, items, on_result, workers, address)
        return
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(items) == 1:
        for k, item in enumerate(items):
            on_result(k, function(item))
        return
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(
        max_workers=min(workers, len(items)), initializer=_worker_init
    ) as pool:
        pending = {pool.submit(function, item): k for k, item in enumerate(items)}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.__getitem__):
                    on_result(pending.pop(future), future.result())
        except BaseException:
            for future in pending:
                future.cancel()
            raise


def die_with_parent() -> None:
    """Ask Linux to end this process when its parent dies (``PR_SET_PDEATHSIG``).

    A pool worker then never outlives a main process that was killed (SIGKILL included), so it
    cannot keep running or hold the caller's output open. Elsewhere this does nothing.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    # the parent may have died before the request took effect
    if os.getppid() == 1:
        os._exit(1)


def _worker_init() -> None:
    die_with_parent()
    # one BLAS / torch thread per worker: the workers already use every core
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _descendants(root: int) -> set[int]:
    """Every process below ``root`` (Linux ``/proc``)."""
    parents: dict[int, int] = {}
    for stat in os.listdir("/proc"):
        if stat.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                with open(f"/proc/{stat}/stat") as f:
                    parents[int(stat)] = int(f.read().rsplit(")", 1)[1].split()[1])
    found: set[int] = set()
    frontier = {root}
    while frontier:
        frontier = {pid for pid, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _start_reaper() -> int | None:
    """Fork a watcher that kills this process's descendants once this process is gone.

    A local Ray starts helper processes (raylet, agents) that can outlive a main process killed
    with SIGKILL; the watcher notes the descendants every half second and, when its parent is
    gone, kills the last ones it saw. Returns its pid (``None`` where there is no ``/proc``).
    """
    if not sys.platform.startswith("linux"):
        return None
    parent = os.getpid()
    pid = os.fork()
    if pid:
        return pid
    try:  # the watcher: no Python-level cleanup of the parent's state on exit
        seen: set[int] = set()
        while os.getppid() == parent:
            seen = _descendants(parent) - {os.getpid()}
            time.sleep(0.5)
        for child in seen:
            with contextlib.suppress(OSError):
                os.kill(child, signal.SIGKILL)
    finally:
        os._exit(0)


def _stop_reaper(pid: int | None) -> None:
    if pid is not None:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)


def _execute_ray(function, items, on_result, workers, address) -> None:
    ray = import_ray()
    started = False
    reaper = None
    if not ray.is_initialized():
        # small start-up options: no dashboard, worker logs stay in Ray's own log folder
        if address is not None:
            ray.init(address=address, log_to_driver=False)
        else:
            reaper = _start_reaper()
            ray.init(
                num_cpus=workers or os.cpu_count() or 1,
                include_dashboard=False,
                log_to_driver=False,
            )
        started = True
    try:
        remote = ray.remote(num_cpus=1)(function)
        pending = {remote.remote(item): k for k, item in enumerate(items)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                on_result(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()
        _stop_reaper(reaper)


__all__ = ["BACKENDS", "RAY_INSTALL_HINT", "check_backend", "execute", "import_ray"]
