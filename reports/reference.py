"""The paper's printed numbers (a protocol's `[[published]]` rows, `i2pbench.published`) as reported rows.

`paper_tables` groups the rows by paper table and gives each the layout its rows have:
- `scene_blocks`: IR/RR values per test column and AVG (Tables 1 and 2): rows of the cross-scene and
  per-dataset blocks;
- `scene_metrics`: values per test column of several metrics, pose errors among them (Table 4, TUM):
  rows of the per-scene pose-error blocks;
- `compact`: one AVG value per method and metric (Tables 3, 5, 6, 10, the ablations): compact tables;
- `paper_columns`: columns the suite does not measure (the runtime table's stages): not shown.
`reported_rows` turns the rows that fit a block into `Row`s looked up column by column (metric, key);
`fill_deltas` sets the measured rows' "measured minus reported" deltas.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from i2pbench.published import AVG, PublishedRow

from .model import Block, Column, Row

PUBLISHED_METRICS = {"RTE_m": "RTE", "RRE_deg": "RRE"}  # a published metric name -> the suite's
SCENE_BLOCK_METRICS = {"IR", "RR"}


@dataclass(frozen=True)
class PaperTable:
    """One paper table the protocol carries: its name as printed (`Table 3 (tab:res_3)`), its layout
    (see the module docstring) and its rows in file order."""

    table: str
    layout: str
    rows: list[PublishedRow]

    @property
    def label(self) -> str:
        return self.rows[0].table_label

    @property
    def ablation(self) -> bool:
        """A compact table whose rows carry switches or settings (the ablations' own layouts)."""
        return self.layout == "compact" and any(r.switches or r.settings for r in self.rows)


def suite_metric(row: PublishedRow) -> str:
    """The suite's name of a published row's metric (`RTE_m` -> `RTE`)."""
    return PUBLISHED_METRICS.get(row.metric, row.metric)


def layout_of(rows: Sequence[PublishedRow]) -> str:
    """The layout of one paper table's rows (see the module docstring)."""
    if any(r.paper_columns for r in rows):
        return "paper_columns"
    keys = {k for r in rows for k in r.values}
    if keys <= {AVG}:
        return "compact"
    if AVG in keys and {suite_metric(r) for r in rows} <= SCENE_BLOCK_METRICS:
        return "scene_blocks"
    return "scene_metrics"


def paper_tables(rows: Sequence[PublishedRow]) -> list[PaperTable]:
    """The protocol's rows grouped by paper table, in the order the tables first appear."""
    by_table: dict[str, list[PublishedRow]] = {}
    for row in rows:
        by_table.setdefault(row.table, []).append(row)
    return [PaperTable(table, layout_of(group), group) for table, group in by_table.items()]


def of_layout(rows: Sequence[PublishedRow], layout: str) -> list[PublishedRow]:
    """The rows of every paper table with the given layout."""
    return [r for t in paper_tables(rows) if t.layout == layout for r in t.rows]


def fits(row: PublishedRow, cell: str | None, dataset: str | None, n_cells: int) -> bool:
    """Whether a published row belongs to a block of `cell` (None: pooled over the cells) and `dataset`
    (None: every dataset): its cell is that cell, or it is protocol-wide ("") and the block pooled or the
    protocol's only cell; its dataset is that dataset or unset."""
    cell_ok = row.cell == cell if cell is not None and row.cell else row.cell == "" and (cell is None or n_cells == 1)
    dataset_ok = row.dataset == "" or row.dataset == dataset
    return cell_ok and dataset_ok


def reported_rows(columns: Sequence[Column], rows: Sequence[PublishedRow], rr_threshold: float | None) -> list[tuple[Row, PublishedRow]]:
    """One reported Row per printed method row (its metric rows merged: same method, venue, table, cell,
    dataset, switches and settings), values looked up per column by (metric, key); rows with no value in
    any column are left out. Each comes with its first published row (venue, switches, settings).
    `rr_threshold` is the protocol's RR threshold for the block (a row's own `rr_threshold_m` wins)."""
    groups: dict[tuple, list[PublishedRow]] = {}
    for row in rows:
        key = (row.method, row.venue, row.table, row.cell, row.dataset, tuple(row.switches.items()), tuple(row.settings.items()))
        groups.setdefault(key, []).append(row)
    out = []
    for group in groups.values():
        by_metric = {suite_metric(r): r for r in group}
        values = [by_metric[c.metric].values.get(c.key, math.nan) if c.metric in by_metric and c.key else math.nan for c in columns]
        if all(math.isnan(v) for v in values):
            continue
        own = next((r.rr_threshold_m for r in group if r.rr_threshold_m is not None), None)
        first = group[0]
        row = Row(
            first.method, values, reported=True,
            matches=next((r.matches for r in group if r.matches), ""),
            note="; ".join(dict.fromkeys(r.note for r in group if r.note)),
            rr_threshold=own if own is not None else rr_threshold,
        )  # fmt: skip
        out.append((row, first))
    return out


def fill_deltas(block: Block, delta_columns: list[int]) -> None:
    """Give the block "measured minus reported" columns, those of `delta_columns` where some measured row
    has a value and a reported row whose `matches` names it (the first such) has one too; an RR column
    compares only at one threshold."""
    reported = [r for r in block.rows if r.reported and r.matches]
    pairs = {id(m): next((r for r in reported if r.matches == m.label), None) for m in block.rows if not m.reported}
    deltas = {id(row): [_delta(row, pairs.get(id(row)), c, block.columns[c]) for c in delta_columns] for row in block.rows}
    kept = [k for k in range(len(delta_columns)) if any(math.isfinite(d[k]) for d in deltas.values())]
    block.delta_columns = [delta_columns[k] for k in kept]
    for row in block.rows:
        row.deltas = [deltas[id(row)][k] for k in kept] if kept else []


def _delta(row: Row, ref: Row | None, c: int, column: Column) -> float:
    if ref is None or (column.metric == "RR" and (row.rr_threshold is None or row.rr_threshold != ref.rr_threshold)):
        return math.nan
    return row.values[c] - ref.values[c]


def attach(block: Block, rows: Sequence[PublishedRow], delta_columns: list[int], rr_threshold: float | None) -> set[str]:
    """Append the reported rows of `rows` (already chosen for this block) beneath the measured ones, fill
    the deltas, and return the paper tables they come from."""
    found = reported_rows(block.columns, rows, rr_threshold)
    block.rows += [row for row, _ in found]
    fill_deltas(block, delta_columns)
    return {published.table for _, published in found}
