"""`i2pbench train --protocol P --methods a,b --data DATA --out RUN`: only the training jobs of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .run import PROTOCOL_HELP, load_run_inputs


def main(
    protocol: str = typer.Option(..., "--protocol", help=PROTOCOL_HELP),
    methods: str = typer.Option(..., "--methods", help="Comma-separated method names."),
    data: Path = typer.Option(..., "--data", help="Data root (DATA/<dataset>/<scene>/part-*.parquet)."),
    out: Path = typer.Option(..., "--out", help="The RUN folder; models go to RUN/models/<method>/<hash>/."),
    executor: str = typer.Option("local", "--executor", help="local or process."),
    workers: int = typer.Option(1, "--workers", help="Worker processes for --executor process."),
    set_: Optional[list[str]] = typer.Option(None, "--set", help="Method config value METHOD.KEY=VALUE (repeatable)."),
    device: str = typer.Option("cpu", "--device", help="Torch device handed to the methods' fit."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Train the methods that need training on each protocol cell's training set (`fit`), without
    predicting; a later `i2pbench run` with the same settings and --out reuses the models."""
    from ..config import ConfigError
    from ..method import MethodError
    from ..reader import FormatError
    from ..runner import run_benchmark

    proto, names, overrides = load_run_inputs(protocol, methods, set_, None, None, None)
    try:
        result = run_benchmark(proto, data, out, names, overrides, executor=executor, workers=workers, device=device, fit_only=True, progress=progress)
    except (ConfigError, MethodError, FormatError, FileNotFoundError, ValueError, RuntimeError) as exc:
        typer.secho(f"error: {exc}", fg="red", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"models: {result.fits_run} trained, {result.fits_skipped} already trained, under {out / 'models'}")
