"""`i2pbench report RUN --out DIR --format latex,markdown,csv`."""

from __future__ import annotations

from pathlib import Path

import typer


def main(
    run: Path = typer.Argument(..., help="RUN directory written by `i2pbench run` (results.parquet, summary.json, config.json)."),
    out: Path = typer.Option(None, "--out", help="Output folder (default RUN/report)."),
    formats: str = typer.Option("latex,markdown,csv", "--format", help="Comma-separated table formats: latex, markdown, csv."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Also draw the PNG figures."),
) -> None:
    """Write a run's tables, figures and web page.

    The paper's tables (IR/RR per scene and per dataset, the compact and pooled tables, pose errors per
    dataset, runtime per stage) with the paper's printed rows beside the measured ones, the figures (RR
    against its threshold and the prior noise, methods' correspondences side by side, segments) and
    report.html, which holds them all; see docs/report.md."""
    from ..reports.build import parse_formats, write_report

    try:
        files = write_report(run, out or run / "report", parse_formats(formats), figures)
    except (ValueError, FileNotFoundError) as exc:  # RunFormatError is a ValueError
        typer.secho(f"error: {exc}", fg="red", err=True)
        raise typer.Exit(1) from None
    for name, paths in files.tables.items():
        typer.echo(f"{name}: {', '.join(str(p) for p in paths)}")
    for path in files.documents + files.figures:
        typer.echo(str(path))
