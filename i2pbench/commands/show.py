"""`i2pbench show DATA SAMPLE_ID --out FILE.png`."""

from __future__ import annotations

from pathlib import Path

import typer


def main(
    data: Path = typer.Argument(..., help="Data root."),
    sample_id: str = typer.Argument(..., help="Sample id, dataset/scene/sequence/frame."),
    out: Path = typer.Option(..., "--out", help="PNG to write."),
    max_points: int = typer.Option(50000, help="Draw at most this many points (seeded subsample)."),
) -> None:
    """Draw a sample: its cloud projected into its image by the GT pose.

    Points are coloured by depth; the 2D/3D segments and their edges are drawn when the sample has them."""
    from ..reader import SampleReader
    from ..visualize import render_sample

    sample = SampleReader(data, sample_ids=[sample_id]).get(sample_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    render_sample(sample, out, max_points=max_points)
    typer.echo(f"wrote {out}")
