"""Redraw the documentation's figure of result rows from the rows kept in ``docs/results``.

Usage: ``python scripts/docs_figures.py [--results docs/results] [--out docs]``. Writes
``fig5_fraction_by_team_size.png``: paper Figure 5 of the previous release's 20-trial sweep
(``sweep-20-trials.csv``), drawn by
``perimeter_defense.experiments.figures.plot_fraction_by_team_size``; and, when
``large-n.csv`` is there, ``fig5_large_n.png``: the same figure of release 0.2.0's games at
N = 200, 500 and 1000.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from perimeter_defense.experiments.figures import plot_fraction_by_team_size
from perimeter_defense.experiments.results import load_rows
from perimeter_defense.plotting.style import save_figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("docs/results"), help="rows folder")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="folder of the figure")
    args = parser.parse_args()
    rows = load_rows(args.results / "sweep-20-trials.csv")
    fig = plot_fraction_by_team_size(
        rows, title="previous release, 20 paired games per size (perimeter-defense evaluate)"
    )
    save_figure(fig, args.out / "fig5_fraction_by_team_size.png")
    print(f"wrote {args.out / 'fig5_fraction_by_team_size.png'}")
    large = args.results / "large-n.csv"
    if large.exists():
        fig = plot_fraction_by_team_size(
            load_rows(large),
            title="release 0.2.0, large teams (evaluate, 10 / 5 / 3 paired games)",
        )
        save_figure(fig, args.out / "fig5_large_n.png")
        print(f"wrote {args.out / 'fig5_large_n.png'}")


if __name__ == "__main__":
    main()
