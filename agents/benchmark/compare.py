"""Compare a benchmark's tables with the published ones (``results/benchmark/`` of the project).

A benchmark rerun on another machine does not give the same last digits: the float
arithmetic of the compiled kernels and of torch differs between CPUs, and in the chaotic
conditions of the generalization table (``robust``: 8 episodes) small differences grow.
Measured on the 2-core test machine against the committed round-7 tables: at most
4.3e-4 relative in ``benchmark.csv`` (``cvar10_settled_rmse``; 2.5e-4 on a settled RMSE),
up to 14 % in ``generalization.csv``'s ``robust`` cells (the learned agents under plant
variation: settled RMSE 3.3 %, worst-10 % RMSE 6.7 %, effort 14 %; every other cell within
0.6 %).  So the test here is a tolerance per table (:data:`TABLE_RTOL` relative plus
:data:`ATOL` absolute on every number, exact on text); timing columns
(:data:`TIMING_COLUMNS`) are not compared.  A difference is information, not a
failure: the benchmark prints it and exits 0.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "RTOL",
    "TABLE_RTOL",
    "ATOL",
    "TIMING_COLUMNS",
    "TABLE_KEYS",
    "CellDiff",
    "TableComparison",
    "compare_tables",
    "compare_csv",
    "read_csv",
]

#: relative tolerance on every number of a table (CPU differences show in the 4th-6th digit)
RTOL = 1e-3
#: the relative tolerance of each published table: benchmark.csv's 100 episodes reproduce to RTOL;
#: generalization.csv's 8-episode out-of-distribution cells amplify CPU differences (14 % measured)
TABLE_RTOL = {"benchmark.csv": RTOL, "generalization.csv": 0.2}
#: absolute tolerance (numbers near 0, e.g. an oracle's settled IQM of 6e-4)
ATOL = 1e-6
#: columns that measure time, not the controller: never compared
TIMING_COLUMNS = ("predict_ms_per_step",)
#: the columns that name a row of each table
TABLE_KEYS = {"benchmark.csv": ("controller",), "generalization.csv": ("controller", "condition")}


def read_csv(path: Path | str) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@dataclass(frozen=True)
class CellDiff:
    row: str
    column: str
    new: str
    published: str


@dataclass
class TableComparison:
    """What differs between a run's table and the published one."""

    name: str
    differing: list[CellDiff] = field(default_factory=list)  # cells beyond the tolerance
    only_published: list[str] = field(default_factory=list)  # rows
    only_new: list[str] = field(default_factory=list)
    columns_only_published: list[str] = field(default_factory=list)
    columns_only_new: list[str] = field(default_factory=list)
    largest: tuple[float, str, str] | None = None  # (relative difference, row, column) of the compared numbers
    rtol: float = RTOL
    atol: float = ATOL

    @property
    def equal(self) -> bool:
        return not (
            self.differing
            or self.only_published
            or self.only_new
            or self.columns_only_published
            or self.columns_only_new
        )

    def summary(self, max_cells: int = 8) -> str:
        """One paragraph: ``reproduces the published table (largest difference ...)`` or what differs."""
        tol = f"relative {self.rtol:g} + absolute {self.atol:g}"
        big = (
            "no number differs"
            if self.largest is None or self.largest[0] == 0.0
            else f"largest difference {self.largest[0]:.1e} (relative) in {self.largest[1]}/{self.largest[2]}"
        )
        if self.equal:
            return f"{self.name}: reproduces the published table ({big}; tolerance {tol})"
        parts = []
        if self.differing:
            rows = sorted({d.row for d in self.differing})
            cols = sorted({d.column for d in self.differing})
            cells = "; ".join(
                f"{d.row}/{d.column} {d.new} (published {d.published})" for d in self.differing[:max_cells]
            )
            more = f"; and {len(self.differing) - max_cells} more" if len(self.differing) > max_cells else ""
            parts.append(
                f"{len(self.differing)} cells beyond the tolerance in {len(rows)} rows "
                f"(columns {', '.join(cols)}): {cells}{more}"
            )
        if self.only_published:
            parts.append(f"rows only in the published table: {', '.join(self.only_published)}")
        if self.only_new:
            parts.append(f"rows only in this run: {', '.join(self.only_new)}")
        if self.columns_only_published:
            parts.append(f"columns only in the published table: {', '.join(self.columns_only_published)}")
        if self.columns_only_new:
            parts.append(f"columns only in this run: {', '.join(self.columns_only_new)}")
        return (
            f"{self.name}: DIFFERS from the published table (tolerance {tol}): "
            + "; ".join(parts)
            + f" (elsewhere {big})"
        )


def _number(text: str) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def compare_tables(
    new: Sequence[Mapping[str, str]],
    published: Sequence[Mapping[str, str]],
    key: Sequence[str],
    name: str = "table",
    ignore: Sequence[str] = TIMING_COLUMNS,
    rtol: float | None = None,
    atol: float = ATOL,
) -> TableComparison:
    """Rows matched by ``key`` (columns); cells compared as numbers within ``rtol``/``atol``
    where both parse as numbers (NaN equals NaN), else as text; ``ignore``d columns skipped.
    ``rtol``: by default the table's own, :data:`TABLE_RTOL` of ``name`` (else :data:`RTOL`)."""
    if rtol is None:
        rtol = TABLE_RTOL.get(name, RTOL)
    if rtol < 0 or atol < 0:
        raise ValueError(f"tolerances must be >= 0, got rtol={rtol}, atol={atol}")

    def label(r: Mapping[str, str]) -> str:
        missing = [k for k in key if k not in r]
        if missing:
            raise ValueError(f"{name}: no key column {missing[0]!r}")
        return "/".join(str(r[k]) for k in key)

    a = {label(r): r for r in new}
    b = {label(r): r for r in published}
    cols_a = list(new[0]) if new else []
    cols_b = list(published[0]) if published else []
    out = TableComparison(
        name,
        rtol=rtol,
        atol=atol,
        only_published=[k for k in b if k not in a],
        only_new=[k for k in a if k not in b],
        columns_only_published=[c for c in cols_b if c not in cols_a and c not in ignore],
        columns_only_new=[c for c in cols_a if c not in cols_b and c not in ignore],
    )
    columns = [c for c in cols_a if c in cols_b and c not in ignore and c not in key]
    largest: tuple[float, str, str] | None = None
    for row in (k for k in a if k in b):
        for c in columns:
            x, y = a[row].get(c, ""), b[row].get(c, "")
            fx, fy = _number(x), _number(y)
            if fx is None or fy is None:
                if x != y:
                    out.differing.append(CellDiff(row, c, x, y))
                continue
            if math.isnan(fx) or math.isnan(fy):
                if not (math.isnan(fx) and math.isnan(fy)):
                    out.differing.append(CellDiff(row, c, x, y))
                continue
            d = abs(fx - fy)
            scale = max(abs(fx), abs(fy))
            rel = d / scale if scale > 0 else 0.0
            if d > atol + rtol * scale:
                out.differing.append(CellDiff(row, c, x, y))
            elif largest is None or rel > largest[0]:
                largest = (rel, row, c)
    out.largest = largest
    return out


def compare_csv(
    new_path: Path | str, published_path: Path | str, key: Sequence[str] | None = None, **kw
) -> TableComparison:
    """:func:`compare_tables` of two CSV files (``key``: by default :data:`TABLE_KEYS` of the file name)."""
    name = Path(new_path).name
    if key is None:
        if name not in TABLE_KEYS:
            raise ValueError(f"no row key known for {name!r}; give key=")
        key = TABLE_KEYS[name]
    return compare_tables(read_csv(new_path), read_csv(published_path), key, name=name, **kw)
