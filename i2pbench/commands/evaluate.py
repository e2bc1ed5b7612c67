"""`i2pbench evaluate --data DATA --predictions PRED.parquet --rr-threshold 0.05 --out DIR`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def _thresholds(pairs: list[str]) -> dict[str, float]:
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            out[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise typer.BadParameter(f"expected DATASET=METRES, got {pair!r}", param_hint="--rr-threshold-for")
    return out


def main(
    data: Path = typer.Option(..., "--data", help="Data root (DATA/<dataset>/<scene>/part-*.parquet)."),
    predictions: Path = typer.Option(..., "--predictions", help="Predictions file (Parquet, format_version 1)."),
    out: Path = typer.Option(..., "--out", help="Folder for results.parquet and summary.json."),
    rr_threshold: float = typer.Option(0.05, "--rr-threshold", help="RR: RMSE below this many metres counts as registered."),
    rr_threshold_for: Optional[list[str]] = typer.Option(None, "--rr-threshold-for", help="Per-dataset RR threshold, DATASET=METRES (repeatable), e.g. 7scenes=0.025."),
    ir_radius: float = typer.Option(0.05, "--ir-radius", help="IR: 3D acceptance radius in metres."),
    ir_px_radius: float = typer.Option(8.0, "--ir-px-radius", help="IR_px: reprojection acceptance radius in pixels."),
    fmr_threshold: float = typer.Option(0.1, "--fmr-threshold", help="FMR: a sample counts when IR >= this."),
    pnp: str = typer.Option("reference", "--pnp", help="Pose from correspondences: 'reference' (P3P RANSAC, 50000 it, 8 px) or 'fast' (USAC MAGSAC + refinement)."),
    pnp_refine: Optional[bool] = typer.Option(None, "--pnp-refine/--no-pnp-refine", help="Force LM refinement on the inliers on or off (default: the setting's)."),
    seed: int = typer.Option(0, "--seed", help="Seed of RANSAC (combined with each sample id) and of the bootstrap."),
    bootstrap: int = typer.Option(1000, "--bootstrap", help="Bootstrap resamples for the RR/IR intervals (0 = none)."),
    dataset: Optional[list[str]] = typer.Option(None, "--dataset", help="Only this dataset (repeatable)."),
    scene: Optional[list[str]] = typer.Option(None, "--scene", help="Only this scene, NAME or DATASET/NAME (repeatable)."),
    split: Optional[list[str]] = typer.Option(None, "--split", help="Only this split: train, val or test (repeatable)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Score a predictions file against a dataset: writes DIR/results.parquet (one row per sample) and
    DIR/summary.json (overall, per dataset, per scene, with metric definitions) and prints the table.
    Samples missing from the predictions count as failed registrations."""
    from ..evaluate import EvalConfig, evaluate_data, summary_table, write_evaluation
    from ..predictions import PredictionsError
    from ..reader import FormatError

    try:
        config = EvalConfig(
            rr_threshold=rr_threshold,
            rr_threshold_by_dataset=_thresholds(rr_threshold_for or []),
            ir_radius_m=ir_radius,
            ir_px_radius=ir_px_radius,
            fmr_threshold=fmr_threshold,
            pnp_setting=pnp,
            pnp_refine=pnp_refine,
            seed=seed,
            bootstrap_samples=bootstrap,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    try:
        results, summary, unmatched = evaluate_data(data, predictions, config, datasets=dataset, scenes=scene, splits=split, progress=progress)
    except (PredictionsError, FormatError, FileNotFoundError) as exc:
        typer.secho(f"error: {exc}", fg="red", err=True)
        raise typer.Exit(1)
    if results.empty:
        typer.secho(f"error: no samples selected under {data}", fg="red", err=True)
        raise typer.Exit(1)
    if unmatched:
        shown = ", ".join(unmatched[:5]) + (" ..." if len(unmatched) > 5 else "")
        typer.secho(f"warning: {len(unmatched)} predictions match no selected sample ({shown})", fg="yellow", err=True)
    results_path, summary_path = write_evaluation(out, results, summary)
    typer.echo(summary_table(summary))
    typer.echo(f"wrote {results_path} and {summary_path}")
