"""The paper's tables from result rows: absolute and comparative accuracy (paper Table 1-2).

Metrics (rules section 7): the *absolute accuracy* of a game is captures / N, the *fraction
caught* is captures / intruders (the same number when N = M), each summarised as mean and
standard deviation over trials (population standard deviation, ``ddof = 0``). The
*comparative accuracy* of A vs B is the total captures of A over the total captures of B on
the same trials (paired by seed). Tables come at the paper's two scales: small (N <= 10) and
large (N > 10).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_write_text
from perimeter_defense.policies.registry import paper_method, paper_policy

#: Largest team size of the paper's small scale (Table 1); larger sizes form Table 2.
SMALL_SCALE_MAX = 10
#: Team sizes of the paper's tables.
PAPER_SMALL_SIZES = (2, 4, 6, 8, 10)
PAPER_LARGE_SIZES = (20, 40, 60, 80, 100)

#: The paper's fraction of intruders caught (rules section 8; paper Table 1-2, the expert,
#: greedy, random and mlp rows derived as gnn / comparative accuracy). ``None``: not run.
PAPER_FRACTION: dict[str, dict[int, float | None]] = {
    "gnn": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (0.40, 0.50, 0.53, 0.63, 0.63, 0.53, 0.59, 0.53, 0.55, 0.54),
        )
    ),
    "expert": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (0.50, 0.57, 0.60, 0.69, 0.66, None, None, None, None, None),
        )
    ),
    "greedy": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (0.35, 0.48, 0.46, 0.50, 0.52, 0.47, 0.37, 0.37, 0.36, 0.36),
        )
    ),
    "random": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (0.30, 0.32, 0.28, 0.26, 0.33, 0.31, 0.32, 0.33, 0.31, 0.28),
        )
    ),
    "mlp": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (0.35, 0.30, 0.33, 0.37, 0.40, 0.44, 0.30, 0.21, 0.17, 0.16),
        )
    ),
}

#: The paper's comparative accuracy of gnn vs each policy, as printed in paper Table 1-2.
PAPER_COMPARATIVE: dict[str, dict[int, float]] = {
    "expert": dict(zip(PAPER_SMALL_SIZES, (0.80, 0.87, 0.89, 0.91, 0.95))),
    "greedy": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (1.14, 1.05, 1.14, 1.25, 1.21, 1.13, 1.59, 1.42, 1.52, 1.51),
        )
    ),
    "random": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (1.33, 1.54, 1.88, 2.38, 1.91, 1.71, 1.85, 1.63, 1.77, 1.93),
        )
    ),
    "mlp": dict(
        zip(
            (2, 4, 6, 8, 10, 20, 40, 60, 80, 100),
            (1.14, 1.67, 1.60, 1.72, 1.58, 1.20, 1.94, 2.55, 3.20, 3.37),
        )
    ),
}

#: Order in which policies are listed when present.
POLICY_ORDER = ("gnn", "gnn-paper", "expert", "greedy", "random", "mlp", "mlp-paper")


@dataclass(frozen=True)
class Accuracy:
    """Absolute accuracy and fraction caught of one policy at one team size."""

    policy: str
    team_size: int
    trials: int
    captures: int
    """Total captures over the trials."""
    intruders: int
    """Total intruders over the trials."""
    absolute_mean: float
    absolute_std: float
    fraction_mean: float
    fraction_std: float


@dataclass(frozen=True)
class Comparison:
    """Comparative accuracy of ``reference`` vs ``other`` at one team size, over paired trials."""

    reference: str
    other: str
    team_size: int
    trials: int
    """Trials (seeds) both policies played."""
    reference_captures: int
    other_captures: int

    @property
    def ratio(self) -> float:
        """Total captures of the reference over those of the other (inf if the other has 0)."""
        if self.other_captures == 0:
            return math.inf if self.reference_captures else math.nan
        return self.reference_captures / self.other_captures


def _policy_key(name: str) -> tuple[int, str]:
    return (POLICY_ORDER.index(name) if name in POLICY_ORDER else len(POLICY_ORDER), name)


def _check_rows(rows: Sequence[dict[str, Any]]) -> None:
    for k, row in enumerate(rows):
        for key in ("policy", "team_size", "captures"):
            if row.get(key) is None:
                raise PerimeterDefenseError(f"result row {k} lacks {key!r}")


def _intruders(row: dict[str, Any]) -> int:
    m = row.get("n_intruders")
    return int(m) if m is not None else int(row["team_size"])


def accuracies(rows: Sequence[dict[str, Any]]) -> list[Accuracy]:
    """Absolute accuracy and fraction caught per (policy, team size), over trials."""
    _check_rows(rows)
    groups: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[(str(row["policy"]), int(row["team_size"]))].append(row)
    out = []
    for (policy, n), group in sorted(groups.items(), key=lambda g: (_policy_key(g[0][0]), g[0][1])):
        captures = np.array([int(r["captures"]) for r in group], dtype=float)
        intruders = np.array([_intruders(r) for r in group], dtype=float)
        absolute = captures / n if n else np.zeros_like(captures)
        fraction = np.divide(captures, intruders, out=np.zeros_like(captures), where=intruders > 0)
        out.append(
            Accuracy(
                policy,
                n,
                len(group),
                int(captures.sum()),
                int(intruders.sum()),
                float(absolute.mean()),
                float(absolute.std()),
                float(fraction.mean()),
                float(fraction.std()),
            )
        )
    return out


def comparisons(rows: Sequence[dict[str, Any]], reference: str = "gnn") -> list[Comparison]:
    """Comparative accuracy of ``reference`` vs every other policy at every shared team size."""
    _check_rows(rows)
    captures: dict[tuple[str, int], dict[int, int]] = defaultdict(dict)
    for row in rows:
        seed = int(row.get("seed", row.get("trial", 0)) or 0)
        captures[(str(row["policy"]), int(row["team_size"]))][seed] = int(row["captures"])
    out = []
    others = sorted({p for p, _ in captures if p != reference}, key=_policy_key)
    for other in others:
        for n in sorted({m for p, m in captures if p == other}):
            ref = captures.get((reference, n))
            if not ref:
                continue
            theirs = captures[(other, n)]
            seeds = sorted(set(ref) & set(theirs))
            if not seeds:
                continue
            out.append(
                Comparison(
                    reference,
                    other,
                    n,
                    len(seeds),
                    sum(ref[s] for s in seeds),
                    sum(theirs[s] for s in seeds),
                )
            )
    return out


# ----------------------------------------------------------------------------------------
# the paper's tables


@dataclass(frozen=True)
class TableRow:
    """One line of a paper-style table: a metric over team sizes, ours next to the paper's."""

    label: str
    metric: str
    """``absolute``, ``fraction`` or ``comparative``."""
    policy: str
    other: str | None
    values: dict[int, float]
    stds: dict[int, float]
    paper: dict[int, float | None]


@dataclass(frozen=True)
class Table:
    """A paper-style table at one scale."""

    title: str
    scale: str
    sizes: tuple[int, ...]
    rows: tuple[TableRow, ...]


def paper_gnn(rows: Sequence[dict[str, Any]]) -> str:
    """The policy the paper's GNN numbers stand beside: the paper's method when the rows hold
    it, else the project's own network shown in its place (the registry says which)."""
    return paper_policy("gnn", {str(r["policy"]) for r in rows if r.get("policy")})


def _paper_fraction(policy: str, subject: str) -> dict[int, float | None]:
    """The paper's fractions for ``policy``: its GNN column belongs to ``subject``, every
    other row to the policy that is the paper's method (the project's own methods have
    none)."""
    if policy == subject:
        return PAPER_FRACTION["gnn"]
    method = paper_method(policy)
    return PAPER_FRACTION.get(method, {}) if method not in (None, "gnn") else {}


def scale_of(team_size: int) -> str:
    """``small`` for N <= 10, ``large`` above (the paper's split)."""
    return "small" if team_size <= SMALL_SCALE_MAX else "large"


def accuracy_tables(rows: Sequence[dict[str, Any]], reference: str | None = None) -> list[Table]:
    """The paper's Tables 1-2 from our rows: absolute accuracy of every policy and the
    comparative accuracy of ``reference`` (default :func:`paper_gnn`) vs every other, at small
    and at large scale."""
    subject = paper_gnn(rows)
    reference = reference or subject
    acc = accuracies(rows)
    comp = comparisons(rows, reference)
    tables = []
    for scale, title in (
        ("small", "Accuracy for small scales (N <= 10)"),
        ("large", "Accuracy for large scales (N > 10)"),
    ):
        sizes = tuple(sorted({a.team_size for a in acc if scale_of(a.team_size) == scale}))
        if not sizes:
            continue
        lines: list[TableRow] = []
        for policy in sorted({a.policy for a in acc}, key=_policy_key):
            entries = {a.team_size: a for a in acc if a.policy == policy and a.team_size in sizes}
            paper: dict[int, float | None] = {
                n: _paper_fraction(policy, subject).get(n) for n in sizes
            }
            lines.append(
                TableRow(
                    f"Absolute accuracy ({policy} vs. N)",
                    "absolute",
                    policy,
                    None,
                    {n: e.absolute_mean for n, e in entries.items()},
                    {n: e.absolute_std for n, e in entries.items()},
                    paper,
                )
            )
        for other in sorted({c.other for c in comp}, key=_policy_key):
            entries_c = {c.team_size: c for c in comp if c.other == other and c.team_size in sizes}
            if not entries_c:
                continue
            paper_c: dict[int, float | None] = {
                n: (
                    PAPER_COMPARATIVE.get(paper_method(other) or "", {}).get(n)
                    if reference == subject
                    else None
                )
                for n in sizes
            }
            lines.append(
                TableRow(
                    f"Comparative accuracy ({reference} vs. {other})",
                    "comparative",
                    reference,
                    other,
                    {n: c.ratio for n, c in entries_c.items()},
                    {},
                    paper_c,
                )
            )
        tables.append(Table(title, scale, sizes, tuple(lines)))
    return tables


def fraction_table(rows: Sequence[dict[str, Any]]) -> Table:
    """Fraction of intruders caught, every policy at every team size, next to rules section 8."""
    acc = accuracies(rows)
    subject = paper_gnn(rows)
    sizes = tuple(sorted({a.team_size for a in acc}))
    lines = []
    for policy in sorted({a.policy for a in acc}, key=_policy_key):
        entries = {a.team_size: a for a in acc if a.policy == policy}
        lines.append(
            TableRow(
                policy,
                "fraction",
                policy,
                None,
                {n: e.fraction_mean for n, e in entries.items()},
                {n: e.fraction_std for n, e in entries.items()},
                {n: _paper_fraction(policy, subject).get(n) for n in sizes},
            )
        )
    return Table("Fraction of intruders caught", "all", sizes, tuple(lines))


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if math.isinf(value):
        return "inf"
    return f"{value:.{digits}f}"


def table_markdown(table: Table, with_std: bool = True, with_paper: bool = True) -> str:
    """A table as GitHub Markdown: ``ours ± std (paper)`` in every cell."""
    head = ["Team size", *map(str, table.sizes)]
    lines = [
        f"**{table.title}**" + (" — ours ± std over trials (paper)" if with_paper else ""),
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in table.rows:
        cells = [row.label]
        for n in table.sizes:
            text = _fmt(row.values.get(n))
            if with_std and n in row.stds and n in row.values:
                text += f" ± {_fmt(row.stds[n])}"
            if with_paper and row.paper.get(n) is not None:
                text += f" ({_fmt(row.paper[n])})"
            cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tables_markdown(rows: Sequence[dict[str, Any]], reference: str | None = None) -> str:
    """Every table (Tables 1-2 and the fraction caught) as Markdown."""
    parts = [table_markdown(t) for t in accuracy_tables(rows, reference)]
    parts.append(table_markdown(fraction_table(rows)))
    return "\n".join(parts)


CSV_FIELDS = ("table", "scale", "metric", "policy", "other", "team_size", "value", "std", "paper")


def tables_csv(rows: Sequence[dict[str, Any]], reference: str | None = None) -> str:
    """Every table in tidy long form: one line per (table, metric, policy, size)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for table in [*accuracy_tables(rows, reference), fraction_table(rows)]:
        for row in table.rows:
            for n in table.sizes:
                if n not in row.values:
                    continue
                writer.writerow(
                    {
                        "table": table.title,
                        "scale": scale_of(n) if table.scale == "all" else table.scale,
                        "metric": row.metric,
                        "policy": row.policy,
                        "other": row.other or "",
                        "team_size": n,
                        "value": _csv_num(row.values[n]),
                        "std": _csv_num(row.stds.get(n)),
                        "paper": _csv_num(row.paper.get(n)),
                    }
                )
    return buffer.getvalue()


def _csv_num(value: float | None) -> str:
    if value is None:
        return ""
    return repr(float(value)) if math.isfinite(value) else str(value)


def write_tables(
    rows: Sequence[dict[str, Any]], out: str | os.PathLike, reference: str | None = None
) -> tuple[Path, Path]:
    """Write ``tables.md`` and ``tables.csv`` into ``out`` (atomically); returns both paths."""
    out = Path(out)
    md, cs = out / "tables.md", out / "tables.csv"
    atomic_write_text(md, tables_markdown(rows, reference))
    atomic_write_text(cs, tables_csv(rows, reference))
    return md, cs
