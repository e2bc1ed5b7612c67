"""`i2pbench segment DATA --segmenter NAME`: (re)compute seg2d, seg3d and edges of a prepared dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def main(
    data: Path = typer.Argument(..., help="Data root (holds <dataset>/manifest.json and <dataset>/<scene>/part-*.parquet)."),
    segmenter: str = typer.Option("felzenszwalb", "--segmenter", help="felzenszwalb, slic, sam, mobile_sam, masks or oracle."),
    dataset: Optional[list[str]] = typer.Option(None, "--dataset", help="Only these datasets (repeatable)."),
    raw: Optional[Path] = typer.Option(None, "--raw", help="Raw root of the dataset: reload the frames fused into each cloud (else each sample's own image and depth are the only frame)."),
    options: Optional[list[str]] = typer.Option(None, "--set", help="SECTION.KEY=VALUE with SECTION segmenter, fusion or edges (repeatable), e.g. --set segmenter.scale=300."),
) -> None:
    """Segment every sample in place, part by part: each part is rewritten to a temporary file and renamed
    over the old one, then its SHA-256 in the manifest is updated."""
    from ..config import parse_assignments
    from ..segment.rewrite import segment_dataset

    sections = parse_assignments(list(options or []), "--set")
    report = segment_dataset(data, segmenter, sections, datasets=dataset or None, raw_root=raw, progress=typer.echo)
    typer.echo(report.summary())
