"""A small reader of the tables in a paper's LaTeX source, for checking transcribed numbers against it.

`paper_tables(text)` returns every `table` environment in source order (its number as LaTeX prints it),
with its label, caption and blocks: the rows between two rules (`\\hline`, `\\toprule`, ...) alternate
between a header block and a body block. Cells are cleaned of formatting (`\\textbf`, `\\textcolor{..}`,
`\\rowcolor{..}`, math shifts, braces); commented-out lines are dropped, as LaTeX drops them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

RULE = re.compile(r"\\(?:hline|toprule|midrule|bottomrule)")
SYMBOLS = {r"\rightarrow": "->", r"\dag": "†", r"\checkmark": "✓", r"\%": "%", r"\_": "_", "~": " "}
DROPPED_WITH_ARGUMENT = ("rowcolor", "textcolor", "cite")  # the first braced argument goes too
DROPPED = ("textbf", "mathbf", "text")


@dataclass(frozen=True)
class Block:
    """A header row and the body rows under it, as lists of cleaned cells."""

    header: list[str]
    rows: list[list[str]]


@dataclass(frozen=True)
class PaperTable:
    """One `table` environment: LaTeX number, label, caption text and blocks."""

    number: int
    label: str
    caption: str
    blocks: list[Block]

    @property
    def name(self) -> str:
        """`Table N (label)`, as the protocol files' `table` keys spell it."""
        return f"Table {self.number} ({self.label})"


def uncomment(text: str) -> str:
    """The text without LaTeX comments (an unescaped % to the end of its line)."""
    return "\n".join(re.sub(r"(?<!\\)%.*", "", line) for line in text.splitlines())


def braced(text: str, start: int) -> tuple[str, int]:
    """The content of the brace group opening at `text[start]` and the index just past it."""
    assert text[start] == "{", text[start : start + 20]
    depth = 0
    for k in range(start, len(text)):
        depth += {"{": 1, "}": -1}.get(text[k], 0)
        if depth == 0:
            return text[start + 1 : k], k + 1
    raise ValueError(f"unbalanced braces from {text[start:start + 40]!r}")


def clean(cell: str) -> str:
    """A cell's printed text: formatting commands, math shifts and braces removed, symbols spelled out."""
    for name in DROPPED_WITH_ARGUMENT:
        while (at := cell.find("\\" + name + "{")) >= 0:
            _, end = braced(cell, at + len(name) + 1)
            cell = cell[:at] + cell[end:]
    for latex, plain in SYMBOLS.items():
        cell = cell.replace(latex, plain)
    cell = re.sub(r"\s*\\times\s*", "x", cell)
    cell = re.sub(r"\\(" + "|".join(DROPPED) + r")\b", "", cell)
    cell = re.sub(r"\\([A-Za-z]+)", r"\1", cell)  # Greek letters: \beta -> beta
    cell = re.sub(r"[{}$^]", "", cell)
    return " ".join(cell.split())


def _command_argument(text: str, command: str) -> str:
    at = text.find("\\" + command + "{")
    return braced(text, at + len(command) + 1)[0] if at >= 0 else ""


def _blocks(body: str) -> list[Block]:
    segments = [[[clean(c) for c in row.split("&")] for row in part.split(r"\\") if row.strip()] for part in RULE.split(body)]
    segments = [s for s in segments if s]
    headers = segments[::2]
    assert len(segments) % 2 == 0 and all(len(h) == 1 for h in headers), f"rules do not alternate header and body blocks: {segments}"
    return [Block(header[0], rows) for header, rows in zip(headers, segments[1::2])]


def paper_tables(text: str) -> list[PaperTable]:
    """Every `table` environment of a LaTeX source, in order, numbered as LaTeX numbers them."""
    tables = []
    for number, match in enumerate(re.finditer(r"\\begin\{table\*?\}(.*?)\\end\{table\*?\}", uncomment(text), re.S), 1):
        env = match.group(1)
        spec_at = env.index(r"\begin{tabular}") + len(r"\begin{tabular}")
        _, body_at = braced(env, spec_at)
        body = env[body_at : env.index(r"\end{tabular}")]
        tables.append(PaperTable(number, _command_argument(env, "label"), clean(_command_argument(env, "caption")), _blocks(body)))
    return tables


def number(cell: str) -> tuple[float | None, float | None]:
    """(value, printed gain in %) of a cell such as `0.893 (+6.7%)` or `144.2 ms`; (None, None) for `N/A`."""
    if cell == "N/A":
        return None, None
    found = re.fullmatch(r"([0-9]+(?:\.[0-9]+)?)(?: ms)?(?: \(\+([0-9.]+)%\))?", cell)
    assert found, f"not a number: {cell!r}"
    return float(found.group(1)), float(found.group(2)) if found.group(2) else None
