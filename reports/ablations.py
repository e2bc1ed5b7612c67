"""The paper's ablation tables in its layouts, measured variants beside the printed rows.

- `switch` layout (Tables 7, 9, 12: check marks or a named scheme): one row per variant, measured rows
  then the printed ones; a text column per switch (✓ or empty) or setting (its value), then the table's
  metrics (Precision = edge precision, IR, RR) and Δ columns against the printed row of the same setup.
- `sweep` layout (Tables 8, 11, 13: one numeric setting): the setting's values as columns, a block per
  metric with the measured row (each column from the variant with that value) and the printed row.

Which measured rows belong to a table: the rows a printed row `matches`, and every row of a method that
describes its paper setup (a class attribute `paper_setup`: key -> (config fields, value of a config),
e.g. `i2pbench.methods.hgi2p.ablation.PAPER_SETUP`) whose config differs from a matched row's (or, when
the table matches none, from the row named after its method) only in the fields of the table's keys.
A measured row's switch and setting cells come from its own config through `paper_setup`.
"""

from __future__ import annotations

import math
from typing import Any

from i2pbench.errors import PluginError
from i2pbench.method import METHODS
from i2pbench.published import AVG, PublishedRow

from . import reference
from .model import Block, Column, Row, Table
from .reference import PaperTable
from .tables import SceneStats, _metric_label, _number, _protocol_threshold, _slug, _table, _threshold, row_of
from .run_data import RunData

METRIC_LABELS = {"edge_precision": "Precision"}
EDGE_PRECISION = (
    "Precision (edge precision): per sample, the share of the predicted I2P edges (the predicted IoU E^ at "
    "least the method's edge_threshold) that are GT edges (IoU > 0 of the 2D segment and the 3D segment projected "
    "with the GT pose; `i2pbench.metrics.edge_precision`); the mean over a scene's samples, then over the "
    "scenes; N/A for a row whose method predicts no edges in the data's segment ids."
)


def _keys(rows: list[PublishedRow]) -> list[str]:
    return list(dict.fromkeys([*(k for r in rows for k in r.switches), *(k for r in rows for k in r.settings)]))


def is_sweep(paper: PaperTable) -> bool:
    """One numeric setting and no switch: the values become columns."""
    return len(_keys(paper.rows)) == 1 and all(len(r.settings) == 1 and not r.switches and not isinstance(next(iter(r.settings.values())), str) for r in paper.rows)


def _described(run: RunData, label: str) -> dict[str, Any] | None:
    """The `paper_setup` of a method row's method (None: the method has none or is unknown here)."""
    entry = run.summary.get("methods", {}).get(label, {})
    try:
        return getattr(METHODS.get(entry.get("method", label)), "paper_setup", None)
    except PluginError:
        return None


def setups(run: RunData) -> dict[str, dict[str, Any]]:
    """Per method row whose method has a `paper_setup`: the value of every paper key its config holds."""
    out = {}
    for label, entry in run.summary.get("methods", {}).items():
        described, config = _described(run, label), entry.get("config") or {}
        if described:
            out[label] = {key: value(config) for key, (fields, value) in described.items() if all(f in config for f in fields)}
    return out


def members(run: RunData, rows: list[PublishedRow]) -> list[str]:
    """The measured rows of an ablation table, in the run's order (module docstring)."""
    entries = run.summary.get("methods", {})
    matched = [r.matches for r in rows if r.matches in run.methods]
    bases = list(dict.fromkeys(matched)) or [m for m in run.methods if entries.get(m, {}).get("method") == m]
    keys = _keys(rows)
    out = []
    for label in run.methods:
        if label in matched or label in bases:
            out.append(label)
            continue
        config = entries.get(label, {}).get("config") or {}
        for base in bases:
            described = _described(run, base)
            fields = {f for k in keys if k in described for f in described[k][0]} if described else set()
            other = entries.get(base, {})
            if fields and config and entries.get(label, {}).get("method") == other.get("method"):
                differ = {k for k in set(config) | set(other.get("config", {})) if config.get(k) != other["config"].get(k)}
                if differ and differ <= fields:
                    out.append(label)
                    break
    return out


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "✓" if value else ""
    return f"{value:g}" if isinstance(value, float) else str(value)


def _setup_of(printed: PublishedRow) -> dict[str, Any]:
    """A printed row's switches and settings."""
    return {**printed.switches, **printed.settings}


def _agrees(setup: dict[str, Any], printed: PublishedRow) -> bool:
    wanted = _setup_of(printed)
    return all(k in setup and (setup[k] == v if not isinstance(v, float) else math.isclose(float(setup[k]), v)) for k, v in wanted.items())


def _scope(run: RunData, rows: list[PublishedRow]) -> tuple[str | None, str | None, str]:
    """(cell for `SceneStats.block` (None = pooled), dataset, corner text) of the table's rows."""
    cell, dataset = rows[0].cell, rows[0].dataset
    if not cell and not dataset:
        return (None, None, "every cell pooled") if len(run.cells) > 1 else (next(iter(run.cells)), None, f"cell {next(iter(run.cells))}")
    return cell or next(iter(run.cells)), dataset or None, " / ".join(filter(None, [f"cell {cell}" if cell else "", dataset]))


def _measured(run: RunData, stats: SceneStats, label: str, cell: str | None, dataset: str | None, metrics: list[str]) -> Row:
    block = stats.block(label, cell, dataset)
    return row_of(run, label, [_number(block.get(m)) for m in metrics], _threshold(block))


def switch_table(run: RunData, stats: SceneStats, paper: PaperTable) -> Table:
    """Tables 7, 9 and 12 (module docstring)."""
    rows, keys = paper.rows, _keys(paper.rows)
    metrics = list(dict.fromkeys(reference.suite_metric(r) for r in rows))
    cell, dataset, corner = _scope(run, rows)
    columns = [Column(METRIC_LABELS.get(m, _metric_label(m)), m, AVG) for m in metrics]
    known = setups(run)
    measured = []
    for label in members(run, rows):
        row = _measured(run, stats, label, cell, dataset, metrics)
        printed = next((r for r in rows if r.matches == label), None)
        setup = {**(_setup_of(printed) if printed else {}), **known.get(label, {})}
        row.texts = [_text(setup.get(k, "")) for k in keys]
        measured.append(row)
    found = reference.reported_rows(columns, rows, _protocol_threshold(run, [dataset] if dataset else list(run.main["dataset"].unique())))
    for row, printed in found:
        row.texts = [_text(_setup_of(printed).get(k, "")) for k in keys]
        row.matches = row.matches or next((m.label for m in measured if _agrees(known.get(m.label, {}), printed)), "")
    block = Block(corner, columns, measured + [row for row, _ in found], keys)
    reference.fill_deltas(block, list(range(len(columns))))
    note = f"One row per variant: the measured rows of this run, then the rows {paper.table} prints; a column per switch (✓) or setting. {_members_note()}"
    if "edge_precision" in metrics:
        note += " " + EDGE_PRECISION
    return _table(run, f"paper_{_slug(paper.label)}", "Ablation, one row per variant", note, [block], tuple(metrics), {paper.table})


def sweep_table(run: RunData, stats: SceneStats, paper: PaperTable) -> Table:
    """Tables 8, 11 and 13 (module docstring)."""
    rows = paper.rows
    [key] = _keys(rows)
    values = list(dict.fromkeys(next(iter(r.settings.values())) for r in rows))
    metrics = list(dict.fromkeys(reference.suite_metric(r) for r in rows))
    cell, dataset, corner = _scope(run, rows)
    known = setups(run)
    shown = members(run, rows)
    by_value = {}
    for value in values:
        printed = [r for r in rows if r.settings[key] == value]
        candidates = [m for m in shown if any(r.matches == m for r in printed)] or [m for m in shown if math.isclose(float(known.get(m, {}).get(key, math.nan)), value)]
        by_value[value] = candidates[0] if candidates else None
    blocks = []
    for metric in metrics:
        columns = [Column(_text(v), metric) for v in values]
        cells = [_number(stats.block(by_value[v], cell, dataset).get(metric)) if by_value[v] else math.nan for v in values]
        measured = row_of(run, "measured", cells)
        printed = [next((r.values.get(AVG, math.nan) for r in rows if r.settings[key] == v and reference.suite_metric(r) == metric), math.nan) for v in values]
        blocks.append(Block(f"{_metric_label(metric)}: {key} ({corner})", columns, [measured, Row(rows[0].method, printed, reported=True)]))
    legend = "; ".join(f"{_text(v)}: {by_value[v] or 'not run'}" for v in values)
    note = f"{paper.table} layout: the values of {key} as columns; the measured row takes each column from the variant with that value ({legend}), the reported row is what the paper prints. {_members_note()}"
    return _table(run, f"paper_{_slug(paper.label)}", f"Sweep of {key}", note, blocks, tuple(metrics), {paper.table})


def _members_note() -> str:
    return "Measured rows: the rows the printed ones match and the variants that differ from them only in the table's switches or settings."


def ablation_tables(run: RunData, stats: SceneStats) -> list[Table]:
    """One table per ablation paper table the protocol carries, in the switch or sweep layout."""
    papers = [p for p in reference.paper_tables(run.published) if p.ablation]
    return [sweep_table(run, stats, p) if is_sweep(p) else switch_table(run, stats, p) for p in papers]
