"""`i2pbench validate DATA`."""

from __future__ import annotations

from pathlib import Path

import typer


def main(data: Path = typer.Argument(..., help="Data root (`DATA/<dataset>/<scene>/part-*.parquet`) or one part file.")) -> None:
    """Check a data root: schema, GT, overlap and manifest hashes.

    Checks every part: schema, lengths, finite poses, non-empty clouds, sane intrinsics, overlap
    recomputed within 0.01, and manifest hashes. Exits non-zero naming each faulty sample or file."""
    from ..validate import validate_data

    report = validate_data(data)
    for warning in report.warnings:
        typer.secho(f"warning: {warning}", fg="yellow", err=True)
    for error in report.errors:
        typer.secho(f"error: {error}", fg="red", err=True)
    datasets = ", ".join(f"{name}: {n}" for name, n in sorted(report.per_dataset.items()))
    typer.echo(f"{report.parts} parts, {report.samples} samples ({datasets}); {len(report.errors)} errors, {len(report.warnings)} warnings")
    if not report.ok:
        raise typer.Exit(1)
