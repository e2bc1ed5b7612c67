"""Markdown rendering of report tables (GitHub tables via tabulate) for READMEs and pull requests; the
paper's reported rows are italic and marked "(reported)". A standalone table says how it was measured
beneath it; report.md (`render_document`) says it once, above all tables."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Collection, Sequence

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


def render_markdown(table: Table, shared: Collection[str] | None = None) -> str:
    """A Markdown section of one table: title, warnings, its one-line caption, one GitHub table per block
    and its footnotes; without `shared` (a standalone file) also how it was measured, else only the
    footnotes not in `shared` (the document states those and the settings once, `render_document`)."""
    parts = [f"### {table.title}", ""]
    parts += [f"> **{escape(w)}**\n" for w in table.warnings]
    parts += [escape(table.caption), ""]
    if not table.blocks:
        parts += ["_No results for this table in the run._", ""]
    for block in table.blocks:
        parts += [_block_markdown(block), ""]
    parts += [f"{escape(note)}  " for note in table.notes if shared is None or note not in shared]
    if shared is None:
        parts += ["", measured([table])]
    return "\n".join(parts).rstrip() + "\n"


def shared_notes(tables: Sequence[Table]) -> list[str]:
    """The footnotes more than one table carries (the marks' legend), in first-seen order."""
    seen = Counter(note for table in tables for note in dict.fromkeys(table.notes))
    return [note for note in dict.fromkeys(n for t in tables for n in t.notes) if seen[note] > 1]


def measured(tables: Sequence[Table], notes: Sequence[str] = ()) -> str:
    """The "How this was measured" section: the run's settings, the shared footnotes and the definitions
    of every metric the tables show, each once."""
    settings = tables[0].settings if tables else {}
    definitions = {name: text for table in tables for name, text in table.definitions.items()}
    parts = ["## How this was measured", ""]
    parts += [f"- **{escape(name)}**: {escape(text)}" for name, text in settings.items()]
    if notes:
        parts += ["", "Marks:", ""] + [f"- {escape(note)}" for note in notes]
    if definitions:
        parts += ["", "Definitions (from the run's summary.json):", ""]
        parts += [f"- **{escape(name)}**: {escape(text)}" for name, text in definitions.items()]
    return "\n".join(parts) + "\n"


def render_document(heading: str, tables: Sequence[Table], pictures: Sequence[str]) -> str:
    """report.md: the heading, how the run was measured (settings, marks, definitions once), every table
    with its one-line caption, then the figures."""
    notes = shared_notes(tables)
    sections = [f"# {heading}", "", measured(tables, notes), "## Tables", "", *(render_markdown(t, notes) for t in tables)]
    return "\n".join(sections) + ("\n## Figures\n\n" + "\n\n".join(pictures) + "\n" if pictures else "")
