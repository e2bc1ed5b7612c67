"""Markdown rendering of report tables (GitHub tables via tabulate) for READMEs and pull requests; the
paper's reported rows are italic and marked "(reported)"."""

from __future__ import annotations

import re

from tabulate import tabulate

from .model import Block, Table


def _style(text: str, bold: bool, italic: bool) -> str:
    text = escape(text)
    if bold:
        text = f"**{text}**"
    return f"*{text}*" if italic and text else text


def _block_markdown(block: Block) -> str:
    best = block.best()
    rows = [[_style(row.method + row.marks, False, row.reported)] + [_style(text, bold, row.reported) for text, bold in block.cells(r, best)] for r, row in enumerate(block.rows)]
    return tabulate(rows, headers=[escape(h) for h in block.header()], tablefmt="github", disable_numparse=True)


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
