"""Published results: the numbers a paper prints for each method of a table, carried by a protocol.

A protocol file lists them as `[[published]]` tables (see docs/published.md). Each `PublishedRow` is one
method's row of one metric block of one paper table: its values keyed by the protocol's column labels
(`C->F`, `RG-1`, `fr1`, ...), `AVG` for the table's average column, or paper-only columns the row declares
in `paper_columns` (e.g. the runtime table's `SAM`); `select` picks rows for a report. The protocol ties
the rows to its cells and labels (`i2pbench.protocol.check_published`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

AVG = "AVG"  # the key of a table's average column: the mean over the row's test columns


def _finite(value: object, what: str) -> float:
    """`value` as a float; ValueError naming `what` unless it is a finite int or float (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class PublishedRow:
    """One method's printed numbers for one metric of one paper table.

    `cell` is a protocol cell ("" = the whole protocol, i.e. its one cell or all of them) and `dataset`
    narrows the columns to that test dataset ("" = all of the cell's), so `AVG` is the mean over those
    columns. `switches` and `settings` are an ablation row's check marks and swept values; `gain_pct` is
    a "(+x%)" printed beside a value; `rr_threshold_m` an RR threshold other than the protocol's; `matches`
    the label of the suite's method measured for this row (for a delta column).
    """

    method: str
    table: str
    metric: str
    values: dict[str, float]
    venue: str = ""
    cell: str = ""
    dataset: str = ""
    switches: dict[str, bool] = field(default_factory=dict)
    settings: dict[str, float | str] = field(default_factory=dict)
    paper_columns: list[str] = field(default_factory=list)
    gain_pct: dict[str, float] = field(default_factory=dict)
    rr_threshold_m: float | None = None
    matches: str = ""
    device: str = ""
    note: str = ""

    def __post_init__(self) -> None:
        for name in ("method", "table", "metric"):
            if not getattr(self, name).strip():
                raise ValueError(f"published row: '{name}' must be non-empty")
        if not self.values:
            raise ValueError(f"published row {self.method!r} ({self.table}, {self.metric}): 'values' is empty")
        object.__setattr__(self, "values", {k: _finite(v, f"values.{k}") for k, v in self.values.items()})
        object.__setattr__(self, "gain_pct", {k: _finite(v, f"gain_pct.{k}") for k, v in self.gain_pct.items()})
        object.__setattr__(self, "settings", {k: v if isinstance(v, str) else _finite(v, f"settings.{k} (a number or a string)") for k, v in self.settings.items()})
        bad = [k for k, v in self.switches.items() if not isinstance(v, bool)]
        if bad:
            raise ValueError(f"switches {bad} must be true or false")
        for what, keys in (("gain_pct", self.gain_pct), ("paper_columns", self.paper_columns)):
            stray = [k for k in keys if k not in self.values]
            if stray:
                raise ValueError(f"{what} keys {stray} are not keys of 'values'")
        if AVG in self.paper_columns or len(set(self.paper_columns)) != len(self.paper_columns):
            raise ValueError(f"paper_columns must be distinct and not '{AVG}', got {self.paper_columns}")
        if self.rr_threshold_m is not None and _finite(self.rr_threshold_m, "rr_threshold_m") <= 0:
            raise ValueError(f"rr_threshold_m must be positive, got {self.rr_threshold_m}")

    @property
    def table_label(self) -> str:
        """The LaTeX label inside `table` (`Table 1 (tab:res_1)` -> `tab:res_1`), else `table` itself."""
        found = re.search(r"\(([^()]*)\)\s*$", self.table)
        return found.group(1) if found else self.table

    def describe(self) -> str:
        """A short name of the row for messages: method, table, metric, cell and dataset."""
        where = "".join(f", {k} '{v}'" for k, v in (("cell", self.cell), ("dataset", self.dataset)) if v)
        return f"{self.method} / {self.table} / {self.metric}{where}"


def select(rows: Iterable[PublishedRow], table: str | None = None, cell: str | None = None, metric: str | None = None, dataset: str | None = None, method: str | None = None) -> list[PublishedRow]:
    """The rows matching every filter given; `table` matches the whole `table` text or its label."""
    return [
        r
        for r in rows
        if (table is None or table in (r.table, r.table_label))
        and all(want is None or want == got for want, got in ((cell, r.cell), (metric, r.metric), (dataset, r.dataset), (method, r.method)))
    ]
