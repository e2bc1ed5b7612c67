"""`write_report`: every table of a RUN in the requested formats, plus the figures, under one folder."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from i2pbench.errors import ConfigError

from .figures import all_figures
from .html import render_html
from .latex import render_latex
from .markdown import render_document, render_markdown
from .contents import all_tables
from .run_data import compared_samples, load_run

FORMATS = ("latex", "markdown", "csv")


@dataclass
class ReportFiles:
    """What a report wrote: table files per format, the combined documents, the figures."""

    tables: dict[str, list[Path]] = field(default_factory=dict)
    documents: list[Path] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)


def parse_formats(text: str) -> tuple[str, ...]:
    """`latex,markdown,csv` -> a tuple; an unknown name is an error naming it."""
    formats = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ConfigError(f"unknown report format(s) {unknown or [text]}; choose from {', '.join(FORMATS)}")
    return formats


def write_report(run_dir: str | Path, out: str | Path, formats: tuple[str, ...] = FORMATS, figures: bool = True) -> ReportFiles:
    """Write `out/tables/<table>.{tex,md,csv}`, `out/report.md` (all Markdown tables and the figures),
    `out/tables.tex` (all LaTeX tables), `out/figures/*.png` and `out/report.html` (everything in one
    self-contained page)."""
    run = load_run(run_dir)
    out = Path(out)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    files = ReportFiles()
    tables = all_tables(run)
    rendered = {"latex": [], "markdown": []}
    for table in tables:
        written = []
        if "latex" in formats:
            rendered["latex"].append(render_latex(table))
            written.append(_write(out / "tables" / f"{table.name}.tex", rendered["latex"][-1]))
        if "markdown" in formats:
            rendered["markdown"].append(render_markdown(table))
            written.append(_write(out / "tables" / f"{table.name}.md", rendered["markdown"][-1]))
        if "csv" in formats:
            path = out / "tables" / f"{table.name}.csv"
            table.to_frame().to_csv(path, index=False)
            written.append(path)
        files.tables[table.name] = written
    if figures:
        files.figures = all_figures(run, out / "figures")
    if rendered["latex"]:
        files.documents.append(_write(out / "tables.tex", "\n".join(rendered["latex"])))
    if rendered["markdown"]:
        pictures = [f"![{p.stem}](figures/{p.name})" for p in files.figures]
        files.documents.append(_write(out / "report.md", render_document(f"Report of {run.root}", tables, pictures)))
    samples = compared_samples(run) if files.figures and run.data_root is not None else []
    files.documents.append(_write(out / "report.html", render_html(f"Report of {run.root}", tables, files.figures, samples)))
    return files


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path
