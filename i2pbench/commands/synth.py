"""`i2pbench synth RAWDIR --layout L`: synthetic raw data in a dataset's native layout."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def main(
    rawdir: Path = typer.Argument(..., help="Folder to create (must be empty or absent; see --overwrite)."),
    layout: str = typer.Option("7scenes", help="Native layout: 7scenes, tum, rgbdv2, scannet or kitti."),
    scenes: int = typer.Option(2, min=1, help="Number of scenes (7-Scenes: each with `sequences_per_scene` sequences)."),
    frames: int = typer.Option(30, min=2, help="Frames per sequence."),
    seed: int = typer.Option(0, help="Seed: the output is a pure function of layout, scenes, frames, seed and config."),
    config: Optional[Path] = typer.Option(None, help="TOML file overriding SynthConfig fields (unknown keys are errors)."),
    overwrite: bool = typer.Option(False, help="Replace RAWDIR if it is an earlier `i2pbench synth` output."),
    executor: str = typer.Option("local", "--executor", help="local, process or ray (the output is identical)."),
    workers: int = typer.Option(1, min=1, help="Worker processes (process) or CPUs of the private local Ray (ray)."),
) -> None:
    """Write synthetic raw data in a dataset's native layout.

    Renders procedural scenes (CPU ray casting) and writes them as the named dataset's raw files, plus
    synth.json and an object-id oracle under RAWDIR/oracle/."""
    from ..synth import synth_config_from_file, synthesize
    from .run import executor_config

    settings = synth_config_from_file(config) if config else None
    summary = synthesize(rawdir, layout, scenes, frames, seed, settings, overwrite, executor_config(executor, workers, None))
    typer.echo(
        f"wrote {summary.files} files for {len(summary.scenes)} {summary.layout} scene(s) "
        f"({', '.join(summary.scenes)}) to {summary.rawdir} in {summary.seconds:.1f} s"
    )
