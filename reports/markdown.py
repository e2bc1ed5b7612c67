"""Markdown rendering of report tables (GitHub tables via tabulate) for READMEs and pull requests."""

from __future__ import annotations

import re

from tabulate import tabulate

from .tables import Block, Table, format_value


def _block_markdown(block: Block) -> str:
    best = block.best()
    rows = []
    for r, row in enumerate(block.rows):
        cells = [escape(row.method + row.marks)]
        for c, column in enumerate(block.columns):
            text = format_value(row.values[c], column)
            cells.append(f"**{text}**" if r in best[c] else text)
        rows.append(cells)
    headers = [escape(block.corner)] + [escape(c.label) for c in block.columns]
    return tabulate(rows, headers=headers, tablefmt="github", disable_numparse=True)


def escape(text: str) -> str:
    """Text with Markdown's emphasis, table and HTML characters escaped (`_`, `*`, `|`, `<`)."""
    return re.sub(r"([_*|\\])", r"\\\1", text).replace("<", "&lt;")


def render_markdown(table: Table) -> str:
    """A Markdown section: title, warnings, caption, one GitHub table per block, footnotes, definitions."""
    parts = [f"### {table.title}", ""]
    parts += [f"> **{escape(w)}**\n" for w in table.warnings]
    parts += [escape(table.caption), ""]
    if not table.blocks:
        parts += ["_No results for this table in the run._", ""]
    for block in table.blocks:
        parts += [_block_markdown(block), ""]
    parts += [f"{escape(note)}  " for note in table.notes]
    if table.definitions:
        parts += ["", "Definitions (from the run's summary.json):", ""]
        parts += [f"- **{escape(name)}**: {escape(text)}" for name, text in table.definitions.items()]
    return "\n".join(parts).rstrip() + "\n"
