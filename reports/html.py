"""`report.html`: the whole report as one self-contained web page (inline CSS, the figures embedded as
base64 PNGs, no script and no network): how the run was measured, every table, the RR curves and a
sample browser (the drawn samples, best / median / worst / failed, each with the methods' correspondences
side by side, one method per column, and its segments).

Each value cell carries its exact number (`data-value`) beside the shown text, so the page can be checked
against `tables/*.csv`.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from html import escape
from pathlib import Path

from .markdown import shared_notes
from .model import Block, Table
from .pictures import file_stem

CSS = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1200px; padding: 0 1em; color: #222; background: #fff; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; } h3 { margin-bottom: .3em; }
table { border-collapse: collapse; margin: .6em 0 1em; font-variant-numeric: tabular-nums; }
th, td { padding: .25em .6em; border-bottom: 1px solid #e4e4e4; text-align: right; }
th:first-child, td:first-child { text-align: left; } thead th { border-bottom: 2px solid #444; background: #f4f6f8; }
tr.reported td { font-style: italic; color: #555; } td.best { font-weight: bold; }
.caption { color: #333; } .warning { color: #b00; font-weight: bold; } .note { font-size: .9em; color: #555; }
dl.settings dt { font-weight: bold; } dl.settings dd { margin: 0 0 .5em 1.5em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; } figcaption { font-size: .9em; color: #555; }
"""


def _image(path: Path) -> str:
    """An <img> holding the PNG itself (base64), so the page needs no file beside it."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{escape(path.stem)}" src="data:image/png;base64,{data}">'


def _block_html(table: Table, index: int, block: Block) -> str:
    best = block.best()
    head = "".join(f"<th>{escape(h)}</th>" for h in block.header())
    rows = []
    n_texts = len(block.text_columns)
    for r, row in enumerate(block.rows):
        cells = [f"<td>{escape(row.method + row.marks)}</td>"]
        values = [*row.values, *row.deltas]
        for k, (text, bold) in enumerate(block.cells(r, best)):
            if k < n_texts:
                cells.append(f"<td>{escape(text)}</td>")
                continue
            label = block.header()[1 + k]
            cells.append(f'<td data-column="{escape(label)}" data-value="{values[k - n_texts]!r}"' + (' class="best"' if bold else "") + f">{escape(text)}</td>")
        rows.append(f'<tr data-method="{escape(row.method)}"' + (' class="reported"' if row.reported else "") + ">" + "".join(cells) + "</tr>")
    return f'<table data-table="{escape(table.name)}" data-block="{index}"><thead><tr>{head}</tr></thead><tbody>' + "".join(rows) + "</tbody></table>"


def _table_html(table: Table, shared: Sequence[str]) -> str:
    parts = [f'<section id="{escape(table.name)}"><h3>{escape(table.title)}</h3>']
    parts += [f'<p class="warning">{escape(w)}</p>' for w in table.warnings]
    parts.append(f'<p class="caption">{escape(table.caption)}</p>')
    parts += [_block_html(table, b, block) for b, block in enumerate(table.blocks)] or ["<p><em>No results for this table in the run.</em></p>"]
    parts += [f'<p class="note">{escape(n)}</p>' for n in table.notes if n not in shared]
    return "".join(parts) + "</section>"


def _measured_html(tables: Sequence[Table], notes: Sequence[str]) -> str:
    settings = tables[0].settings if tables else {}
    definitions = {name: text for table in tables for name, text in table.definitions.items()}
    parts = ['<h2 id="measured">How this was measured</h2><dl class="settings">']
    parts += [f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in settings.items()]
    parts.append("</dl>")
    if notes:
        parts.append("<h3>Marks</h3><ul>" + "".join(f"<li>{escape(n)}</li>" for n in notes) + "</ul>")
    if definitions:
        parts.append("<h3>Definitions (from the run's summary.json)</h3><dl class=\"settings\">" + "".join(f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in definitions.items()) + "</dl>")
    return "".join(parts)


def _samples_html(samples: Sequence[tuple[str, str, str]], figures: dict[str, Path]) -> str:
    """The sample browser: per drawn sample its comparison (one method per column) and its segments."""
    parts = ['<h2 id="samples">Samples</h2>']
    for cell, sample_id, why in samples:
        stem = file_stem(sample_id)
        pictures = [(figures[f"compare_{stem}"], "methods side by side, one per column")] if f"compare_{stem}" in figures else []
        pictures += [(figures[f"segments_{stem}"], "2D and 3D segments, GT edges")] if f"segments_{stem}" in figures else []
        if pictures:
            parts.append(f'<section class="sample"><h3>{escape(why)}: {escape(sample_id)} (cell {escape(cell)})</h3>')
            parts += [f"<figure>{_image(p)}<figcaption>{escape(what)}</figcaption></figure>" for p, what in pictures]
            parts.append("</section>")
    return "".join(parts) if len(parts) > 1 else ""


def render_html(heading: str, tables: Sequence[Table], figures: Sequence[Path], samples: Sequence[tuple[str, str, str]]) -> str:
    """The page: heading, how it was measured, the tables, the RR curves, the sample browser."""
    notes = shared_notes(tables)
    by_stem = {p.stem: p for p in figures}
    curves = [p for p in figures if p.stem.startswith("rr_vs_")]
    body = [f"<h1>{escape(heading)}</h1>", _measured_html(tables, notes), '<h2 id="tables">Tables</h2>', *(_table_html(t, notes) for t in tables)]
    if curves:
        body.append('<h2 id="curves">Registration recall curves</h2>' + "".join(f"<figure>{_image(p)}<figcaption>{escape(p.stem)}</figcaption></figure>" for p in curves))
    body.append(_samples_html(samples, by_stem))
    return f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{escape(heading)}</title><style>{CSS}</style></head><body>' + "\n".join(body) + "</body></html>\n"
