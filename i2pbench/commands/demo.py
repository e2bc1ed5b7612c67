"""`i2pbench demo [--out runs/demo]`: synth -> prepare (-> segments) -> run -> report, resumable."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..demo import DemoConfig  # light: the heavy imports happen inside run_demo

D = DemoConfig


def main(
    out: Path = typer.Option(Path("runs/demo"), "--out", help="Output folder: OUT/raw, OUT/data, OUT/run, OUT/report."),
    scenes: int = typer.Option(D.scenes, "--scenes", help="Synthetic scenes (each with a train and a test sequence)."),
    frames: int = typer.Option(D.frames, "--frames", help="Frames per synthetic sequence."),
    seed: int = typer.Option(D.seed, "--seed", help="Seed of the synthetic scenes."),
    fragment_frames: int = typer.Option(D.fragment_frames, "--fragment-frames", help="Depth frames fused into each point-cloud fragment."),
    stride: int = typer.Option(D.stride, "--stride", help="Every STRIDE-th frame becomes an image sample."),
    segmenter: str = typer.Option(D.segmenter or "none", "--segmenter", help="2D segmenter for seg2d/seg3d/edges when i2pbench.segment is installed; 'none' = no segments."),
    methods: str = typer.Option(",".join(D.methods), "--methods", help="Comma-separated methods to run."),
    max_samples: Optional[int] = typer.Option(None, "--max-samples", help="Cap on samples per test scene."),
    workers: int = typer.Option(D.workers, "--workers", help="Worker processes for prepare and run."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
    train_from_scratch: bool = typer.Option(False, "--train-from-scratch", help="Train matr/hgi2p's tiny presets from scratch instead of starting from the shipped weights."),
) -> None:
    """Run the whole suite on synthetic data; print where the report is.

    Synthetic 7-Scenes-layout data is rendered, prepared, benchmarked and reported; a rerun reuses every
    finished stage."""
    from ..config import from_mapping
    from ..demo import run_demo

    config = from_mapping(DemoConfig, dict(
        scenes=scenes, frames=frames, seed=seed, fragment_frames=fragment_frames, stride=stride,
        segmenter=None if segmenter.lower() == "none" else segmenter,
        methods=tuple(m.strip() for m in methods.split(",") if m.strip()), max_samples=max_samples, workers=workers,
        train_from_scratch=train_from_scratch,
    ), "demo options")  # fmt: skip
    result = run_demo(out, config, echo=typer.echo, progress=progress)
    total = sum(result.seconds.values())
    typer.echo(f"\ndemo finished in {total:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in result.seconds.items())})")
    typer.secho(f"tables:  {result.report / 'report.md'} (Markdown), {result.report / 'tables.tex'} (LaTeX), {result.report / 'tables'}/*.csv", bold=True)
    typer.secho(f"figures: {', '.join(str(p) for p in result.figures)}", bold=True)
