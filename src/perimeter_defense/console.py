"""The ``perimeter-defense`` console script: the CLI behind a guard that is cheap to import.

A Ctrl-C at any moment, even while numpy, numba or PyTorch are still being imported, ends the
command with one line and exit code 130 instead of a traceback. A reader of stdout that goes
away (``perimeter-defense ... | head -2``) ends it quietly with 141, as git does.
"""

from __future__ import annotations


def main() -> int:
    """Run the command line; 130 on Ctrl-C, 141 when stdout's reader is gone."""
    import sys  # already loaded: nothing to interrupt before the guard

    try:
        from perimeter_defense.cli import main as cli_main

        code = cli_main()
        sys.stdout.flush()  # what is still buffered may meet the closed pipe
        return code
    except BrokenPipeError:  # raised only once the command line is imported
        from perimeter_defense.cli import closed_pipe

        return closed_pipe()
    except KeyboardInterrupt:
        try:
            print("perimeter-defense: interrupted", file=sys.stderr)
        except BrokenPipeError:
            pass
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
