"""The ``perimeter-defense`` console script: the CLI behind a guard that is cheap to import.

A Ctrl-C at any moment, even while numpy, numba or PyTorch are still being imported, ends the
command with one line and exit code 130 instead of a traceback. A reader of stdout that goes
away (``perimeter-defense ... | head -2``) ends it quietly with 141, as git does.
"""

from __future__ import annotations


def main() -> int:
    """Run the command line; 130 on Ctrl-C, 141 when stdout's reader is gone."""
    import signal
    import sys  # already loaded: nothing to interrupt before the guard

    interrupted = []

    def on_interrupt(signum: int, frame: object) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    try:
        # Python's own handler, plus a record that the signal came: an extension module
        # interrupted while it loads (numpy's) may turn the KeyboardInterrupt into an ImportError
        signal.signal(signal.SIGINT, on_interrupt)
        _announce_ready()
        from perimeter_defense.cli import main as cli_main

        code = cli_main()
        sys.stdout.flush()  # what is still buffered may meet the closed pipe
        return code
    except BrokenPipeError:  # raised only once the command line is imported
        from perimeter_defense.cli import closed_pipe

        return closed_pipe()
    except KeyboardInterrupt:
        return _interrupted()
    except Exception:
        if interrupted:
            return _interrupted()
        raise


def _interrupted() -> int:
    import sys

    try:
        print("perimeter-defense: interrupted", file=sys.stderr)
    except BrokenPipeError:
        pass
    return 130


def _announce_ready() -> None:
    """Create the file named by ``PERIMETER_DEFENSE_READY_FILE``, if set, once Ctrl-C is
    handled: a supervisor (or a test) that interrupts the command after it knows the signal
    cannot land in the interpreter's own start-up, where no program can catch it."""
    import os

    path = os.environ.get("PERIMETER_DEFENSE_READY_FILE")
    if path:
        with open(path, "a"):
            pass


if __name__ == "__main__":
    raise SystemExit(main())
