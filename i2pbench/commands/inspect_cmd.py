"""`i2pbench inspect DATA`."""

from __future__ import annotations

from pathlib import Path

import typer


def main(
    data: Path = typer.Argument(..., help="Data root."),
    dataset: list[str] = typer.Option(None, "--dataset", help="Only these datasets (repeatable)."),
    csv: Path = typer.Option(None, "--csv", help="Also write the table as CSV here."),
) -> None:
    """Print statistics of a data root per dataset, scene and split.

    Samples, mean points, mean overlap, and 3D segments, edges per segment and mean best edge IoU when
    the data is segmented."""
    from tabulate import tabulate

    from ..dataset_stats import sample_table, scene_summary
    from ..errors import NotFoundError

    summary = scene_summary(sample_table(data, datasets=dataset or None))
    if summary.empty:
        raise NotFoundError(f"{data}: no samples")
    typer.echo(tabulate(summary, headers="keys", tablefmt="github", showindex=False, floatfmt=".3f"))
    if csv:
        summary.to_csv(csv, index=False)
