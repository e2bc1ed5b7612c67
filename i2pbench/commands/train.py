"""`i2pbench train --protocol P --methods a,b --data DATA --out RUN`: only the training jobs of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .run import DATA_HELP, EXECUTOR_HELP, METHODS_HELP, PROTOCOL_HELP, TEST_HELP, executor_config, load_run_inputs, parse_data


def main(
    protocol: Optional[str] = typer.Option(None, "--protocol", help=PROTOCOL_HELP),
    test: Optional[list[str]] = typer.Option(None, "--test", help=TEST_HELP),
    methods: str = typer.Option(..., "--methods", help=METHODS_HELP),
    data: list[str] = typer.Option(..., "--data", help=DATA_HELP),
    out: Path = typer.Option(..., "--out", help="The RUN folder; models go to `RUN/models/<method>/<key>/` unless --models says otherwise."),
    executor: str = typer.Option("local", "--executor", help=EXECUTOR_HELP),
    workers: int = typer.Option(1, "--workers", help="Worker processes (process), or CPUs of the private local Ray (ray)."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address (with --executor ray)."),
    set_: Optional[list[str]] = typer.Option(None, "--set", help="Method row config value LABEL.KEY=VALUE (repeatable)."),
    device: str = typer.Option("cpu", "--device", help="Torch device handed to the methods' fit."),
    models: Optional[Path] = typer.Option(None, "--models", help="Model store shared across runs (default RUN/models)."),
    in_process: bool = typer.Option(False, "--in-process", help="Debugging: train in this process instead of an isolated worker."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Train a protocol's learned methods, without predicting.

    Each method that needs training is fitted on each protocol cell's training set; a later
    `i2pbench run` with the same settings and model store reuses the models. An interrupted training
    resumes from its last checkpoint."""
    from ..runner import run_benchmark

    roots = parse_data(data)
    proto, rows, overrides = load_run_inputs(protocol, test, roots, methods, set_)
    result = run_benchmark(proto, roots, out, rows, overrides, executor=executor_config(executor, workers, address), device=device, fit_only=True, progress=progress, models=models, isolated=not in_process)
    for model, message in result.fits_failed.items():
        typer.secho(f"training failed ({model}): {message}", fg="red")
    typer.echo(f"models: {result.fits_run} trained, {result.fits_skipped} already trained, {len(result.fits_failed)} failed, under {models or out / 'models'}")
    if result.fits_failed:
        raise typer.Exit(1)
