"""What a report table is, before any rendering: a `Table` of `Block`s, each a header line and rows.

A block has a corner label, optional text columns (Venue, an RR threshold, an ablation's switches), value
columns (each with the metric that decides its "best" direction and the key of the paper's printed value
that fills it) and optional delta columns (measured minus reported). Rows are measured method rows or
rows the paper reports (`reported`: italic, marked, never bold). `Block.header` and `Block.cells` give
the text of every cell, so the LaTeX, Markdown and CSV renderers only style and escape.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

# Direction of "better" per metric; runtime columns are lower-is-better, FPS higher; other metrics of a
# paper's tables (edge precision, RR in percent) are higher-is-better with 3 decimals unless listed.
HIGHER_IS_BETTER = {"IR": True, "IR_px": True, "FMR": True, "RR": True, "RMSE": False, "RRE": False, "RTE": False, "time": False, "FPS": True}
DECIMALS = {"IR": 3, "IR_px": 3, "FMR": 3, "RR": 3, "RMSE": 3, "RRE": 3, "RTE": 3, "time": 1, "FPS": 1, "RR_pct": 1}
DELTA = "Δ"


@dataclass
class Column:
    """A value column: its header label, the metric that decides its best value, and `key`, the key of
    a published row's `values` that fills it in a reported row (`C->F`, `fr1`, `AVG`; None: none)."""

    label: str
    metric: str
    key: str | None = None

    @property
    def higher_is_better(self) -> bool:
        return HIGHER_IS_BETTER.get(self.metric, True)

    @property
    def decimals(self) -> int:
        return DECIMALS.get(self.metric, 3)


@dataclass
class Row:
    """One row's values across a block's columns (NaN = no value), with what sets it apart: it reads the
    GT (`oracle`, never bold), reads the image's depth (`rgbd`, never bold against image-only rows), ran
    in the runner's process or without the file-system sandbox (`in_process`, marked) or is a paper's printed row (`reported`: never bold;
    `matches` names the measured row it is compared with, `note` is the protocol's note on it). `label`
    is the run's method row label of a measured row; `rr_threshold` the metres threshold of its RR
    (None: unknown or several); `texts` fill the block's text columns, `deltas` its delta columns."""

    method: str
    values: list[float]
    oracle: bool = False
    rgbd: bool = False
    in_process: bool = False
    reported: bool = False
    label: str = ""
    matches: str = ""
    note: str = ""
    rr_threshold: float | None = None
    texts: list[str] = field(default_factory=list)
    deltas: list[float] = field(default_factory=list)

    @property
    def marks(self) -> str:
        """The marks after the row's name: † reads the GT, (RGB-D) reads depth, ‡ not isolated or not confined, (reported)."""
        return ("†" if self.oracle else "") + (" (RGB-D)" if self.rgbd else "") + ("‡" if self.in_process else "") + (" (reported)" if self.reported else "")

    @property
    def competes(self) -> bool:
        """Whether the row may hold a column's best value at all (not the oracle, not a reported row)."""
        return not self.oracle and not self.reported


@dataclass
class Block:
    """A header line (corner, text column labels, value column labels, deltas) and the rows beneath it;
    `delta_columns` are the indices of the value columns that get a "Δ" column."""

    corner: str
    columns: list[Column]
    rows: list[Row]
    text_columns: list[str] = field(default_factory=list)
    delta_columns: list[int] = field(default_factory=list)

    def best(self) -> list[set[int]]:
        """Per column, the indices of the rows holding the true best value at the displayed precision;
        oracle and reported rows never count, RGB-D rows only compete when no image-only row does, and a
        column with fewer than two competing values has no best."""
        out = []
        image_only = any(row.competes and not row.rgbd for row in self.rows)
        for c, column in enumerate(self.columns):
            candidates = {r: round(row.values[c], column.decimals) for r, row in enumerate(self.rows) if row.competes and not (image_only and row.rgbd) and np.isfinite(row.values[c])}
            if len(candidates) < 2:  # a best needs a comparison: a lone competitor is not bold
                out.append(set())
                continue
            target = (max if column.higher_is_better else min)(candidates.values())
            out.append({r for r, v in candidates.items() if v == target})
        return out

    def header(self) -> list[str]:
        """The header cells: corner, text columns, value columns, then `Δ <label>` per delta column."""
        return [self.corner, *self.text_columns, *(c.label for c in self.columns), *(f"{DELTA} {self.columns[c].label}" for c in self.delta_columns)]

    def cells(self, r: int, best: list[set[int]]) -> list[tuple[str, bool]]:
        """The cells of row `r` after its name as (text, bold): text cells, values (N/A when missing),
        deltas (signed, empty when there is none); only values are ever bold."""
        row = self.rows[r]
        texts = [(t, False) for t in row.texts]
        values = [(format_value(v, c), r in best[k]) for k, (v, c) in enumerate(zip(row.values, self.columns))]
        deltas = [(format_delta(d, self.columns[c]), False) for c, d in zip(self.delta_columns, row.deltas)]
        return texts + values + deltas


@dataclass
class Table:
    """A titled table with its own one-line caption (what only this table is), the definitions of its
    metrics, footnotes, any warnings and the run's settings it shares with every table (every rendering
    shows all of them; a document of several tables states the shared ones once)."""

    name: str
    title: str
    caption: str
    blocks: list[Block]
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    definitions: dict[str, str] = field(default_factory=dict)  # metric -> definition, from summary.json
    settings: dict[str, str] = field(default_factory=dict)  # the run's settings (`captions.settings`), by name

    def to_frame(self) -> pd.DataFrame:
        """Long form: one row per (block, row, value or delta column) with the value, whether it is the
        best, whether the row is reported by the paper, and the row's text cells."""
        records = []
        for b, block in enumerate(self.blocks):
            best = block.best()
            for r, row in enumerate(block.rows):
                base = {"table": self.name, "block": block.corner, "block_index": b, "method": row.method, "uses_ground_truth": row.oracle, "reported": row.reported}
                texts = "; ".join(f"{k}={v}" for k, v in zip(block.text_columns, row.texts) if v)
                for c, column in enumerate(block.columns):
                    records.append({**base, "column": column.label, "metric": column.metric, "value": row.values[c], "best": r in best[c], "texts": texts})
                for c, delta in zip(block.delta_columns, row.deltas):
                    records.append({**base, "column": f"{DELTA} {block.columns[c].label}", "metric": block.columns[c].metric, "value": delta, "best": False, "texts": texts})
        return pd.DataFrame.from_records(records)


def format_value(value: float, column: Column) -> str:
    """The displayed text of a value (N/A when missing)."""
    return "N/A" if not np.isfinite(value) else f"{value:.{column.decimals}f}"


def format_delta(value: float, column: Column) -> str:
    """A signed difference at the column's precision, empty when there is none."""
    return "" if not np.isfinite(value) else f"{value:+.{column.decimals}f}"
