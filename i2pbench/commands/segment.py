"""`i2pbench segment DATA --segmenter NAME`: (re)compute seg2d, seg3d and edges of a prepared dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .run import EXECUTOR_HELP


def main(
    data: Path = typer.Argument(..., help="Data root (holds `<dataset>/manifest.json` and `<dataset>/<scene>/part-*.parquet`)."),
    segmenter: str = typer.Option("felzenszwalb", "--segmenter", help="felzenszwalb, slic, sam, mobile_sam, masks or oracle."),
    dataset: Optional[list[str]] = typer.Option(None, "--dataset", help="Only these datasets (repeatable)."),
    raw: Optional[Path] = typer.Option(None, "--raw", help="Raw root of the dataset: reload the frames fused into each cloud (else each sample's own image and depth are the only frame)."),
    options: Optional[list[str]] = typer.Option(None, "--set", help="SECTION.KEY=VALUE with SECTION segmenter, fusion or edges (repeatable), e.g. --set segmenter.scale=300."),
    own_frame: bool = typer.Option(False, "--own-frame/--no-own-frame", help="Let each image's own 2D labels vote into its cloud's 3D segments (default: only the fragment's other frames do)."),
    executor: str = typer.Option("local", "--executor", help=EXECUTOR_HELP),
    workers: int = typer.Option(1, "--workers", help="Worker processes (process) or CPUs of the private local Ray (ray)."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray only: the address of a running cluster."),
) -> None:
    """(Re)compute the 2D/3D segments and GT edges of a data root.

    Scene by scene: each part is rewritten to a temporary file and renamed over the old one, then the
    scene's SHA-256s in the manifest are updated."""
    from ..config import parse_assignments
    from ..executor import ExecutorConfig
    from ..segment.rewrite import segment_dataset

    sections = parse_assignments(list(options or []), "--set")
    config = ExecutorConfig(executor, workers, address)  # type: ignore[arg-type]  # checked by ExecutorConfig
    report = segment_dataset(data, segmenter, sections, datasets=dataset or None, raw_root=raw, progress=typer.echo, own_frame=own_frame, executor=config)
    typer.echo(report.summary())
