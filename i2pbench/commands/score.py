"""`i2pbench score RUN [--rr-threshold M ...]`: re-score a RUN's stored predictions, calling no method."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .evaluate import EVALUATION_OPTIONS, evaluation_overrides


def main(
    run: Path = typer.Argument(..., help="RUN directory written by `i2pbench run`."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write results.parquet and summary.json here instead of into RUN."),
    rr_threshold: Optional[float] = EVALUATION_OPTIONS["rr_threshold"],
    rr_threshold_for: Optional[list[str]] = EVALUATION_OPTIONS["rr_threshold_for"],
    rr_threshold_method: Optional[list[str]] = EVALUATION_OPTIONS["rr_threshold_method"],
    rr_rule: Optional[str] = EVALUATION_OPTIONS["rr_rule"],
    rr_rte: Optional[float] = EVALUATION_OPTIONS["rr_rte"],
    rr_rre: Optional[float] = EVALUATION_OPTIONS["rr_rre"],
    rre: Optional[str] = EVALUATION_OPTIONS["rre"],
    rte: Optional[str] = EVALUATION_OPTIONS["rte"],
    averaging: Optional[str] = EVALUATION_OPTIONS["averaging"],
    ir_radius: Optional[float] = EVALUATION_OPTIONS["ir_radius"],
    ir_px_radius: Optional[float] = EVALUATION_OPTIONS["ir_px_radius"],
    fmr_threshold: Optional[float] = EVALUATION_OPTIONS["fmr_threshold"],
    pnp: Optional[str] = EVALUATION_OPTIONS["pnp"],
    pnp_refine: Optional[bool] = EVALUATION_OPTIONS["pnp_refine"],
    seed: Optional[int] = EVALUATION_OPTIONS["seed"],
    bootstrap: Optional[int] = EVALUATION_OPTIONS["bootstrap"],
    executor: str = typer.Option("local", "--executor", help="local, process or ray (scoring runs per test scene)."),
    workers: int = typer.Option(1, "--workers", help="Worker processes (process) or CPUs of the private local Ray (ray)."),
) -> None:
    """Re-score a run's stored predictions; no method runs.

    Uses the run's evaluation settings changed by the options given: results.parquet and summary.json
    are rewritten (or written to --out) and the table printed. Only a change of the PnP setting or seed
    estimates poses again; nothing else is recomputed."""
    from ..evaluate import EvalConfig
    from ..runfiles import RunFiles
    from ..runner import load_run_config, score_run
    from .run import executor_config, print_summary

    files = RunFiles(run.resolve())
    stored = load_run_config(files)
    evaluation = EvalConfig.from_dict({**stored["evaluation"], **evaluation_overrides(locals())})
    _, summary = score_run(files, evaluation, executor_config(executor, workers, None), out=out.resolve() if out else None)
    print_summary(summary)
    typer.echo(f"wrote {(out or run) / 'results.parquet'} and {(out or run) / 'summary.json'}")
