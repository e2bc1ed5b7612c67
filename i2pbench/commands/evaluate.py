"""`i2pbench evaluate --data DATA --predictions PRED.parquet --out DIR [evaluation options]`."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer

# The evaluation options `evaluate` and `score` share; None = the default (evaluate) or the run's value (score).
EVALUATION_OPTIONS = {
    "rr_threshold": typer.Option(None, "--rr-threshold", help="RR: RMSE below this many metres counts as registered (default 0.05)."),
    "rr_threshold_for": typer.Option(None, "--rr-threshold-for", help="Per-dataset RR threshold, DATASET=METRES (repeatable), e.g. 7scenes=0.025."),
    "ir_radius": typer.Option(None, "--ir-radius", help="IR: 3D acceptance radius in metres (default 0.05)."),
    "ir_px_radius": typer.Option(None, "--ir-px-radius", help="IR_px: reprojection acceptance radius in pixels (default 8)."),
    "fmr_threshold": typer.Option(None, "--fmr-threshold", help="FMR: a sample counts when IR >= this (default 0.1)."),
    "pnp": typer.Option(None, "--pnp", help="Pose from correspondences: 'reference' (P3P RANSAC, 50000 it, 8 px; default) or 'fast' (USAC MAGSAC + refinement)."),
    "pnp_refine": typer.Option(None, "--pnp-refine/--no-pnp-refine", help="Force LM refinement on the inliers on or off (default: the setting's)."),
    "seed": typer.Option(None, "--seed", help="Seed of RANSAC (combined with each sample id) and of the bootstrap (default 0)."),
    "bootstrap": typer.Option(None, "--bootstrap", help="Bootstrap resamples for the RR/IR intervals (0 = none; default 1000)."),
}
# option name -> EvalConfig field
_FIELDS = {"rr_threshold": "rr_threshold", "ir_radius": "ir_radius_m", "ir_px_radius": "ir_px_radius", "fmr_threshold": "fmr_threshold", "pnp": "pnp_setting", "pnp_refine": "pnp_refine", "seed": "seed", "bootstrap": "bootstrap_samples"}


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


def evaluation_overrides(options: dict[str, Any]) -> dict[str, Any]:
    """The EvalConfig fields the given evaluation options set (options left at None are not set)."""
    out = {field: options[name] for name, field in _FIELDS.items() if options.get(name) is not None}
    if options.get("rr_threshold_for"):
        out["rr_threshold_by_dataset"] = _thresholds(options["rr_threshold_for"])
    return out


def main(
    data: Path = typer.Option(..., "--data", help="Data root (DATA/<dataset>/<scene>/part-*.parquet)."),
    predictions: Path = typer.Option(..., "--predictions", help="Predictions file (Parquet, format_version 1)."),
    out: Path = typer.Option(..., "--out", help="Folder for results.parquet and summary.json."),
    rr_threshold: Optional[float] = EVALUATION_OPTIONS["rr_threshold"],
    rr_threshold_for: Optional[list[str]] = EVALUATION_OPTIONS["rr_threshold_for"],
    ir_radius: Optional[float] = EVALUATION_OPTIONS["ir_radius"],
    ir_px_radius: Optional[float] = EVALUATION_OPTIONS["ir_px_radius"],
    fmr_threshold: Optional[float] = EVALUATION_OPTIONS["fmr_threshold"],
    pnp: Optional[str] = EVALUATION_OPTIONS["pnp"],
    pnp_refine: Optional[bool] = EVALUATION_OPTIONS["pnp_refine"],
    seed: Optional[int] = EVALUATION_OPTIONS["seed"],
    bootstrap: Optional[int] = EVALUATION_OPTIONS["bootstrap"],
    dataset: Optional[list[str]] = typer.Option(None, "--dataset", help="Only this dataset (repeatable)."),
    scene: Optional[list[str]] = typer.Option(None, "--scene", help="Only this scene, NAME or DATASET/NAME (repeatable)."),
    split: Optional[list[str]] = typer.Option(None, "--split", help="Only this split: train, val or test (repeatable)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Score a predictions file against a dataset: writes DIR/results.parquet (one row per sample) and
    DIR/summary.json (overall, per dataset, per scene, with metric definitions) and prints the table.
    Samples missing from the predictions count as failed registrations."""
    from ..errors import NotFoundError
    from ..evaluate import EvalConfig
    from ..scoring import evaluate_data, write_evaluation
    from ..summary import summary_table

    config = EvalConfig.from_dict(evaluation_overrides(locals()))
    results, summary, unmatched = evaluate_data(data, predictions, config, datasets=dataset, scenes=scene, splits=split, progress=progress)
    if results.empty:
        raise NotFoundError(f"no samples selected under {data}")
    if unmatched:
        shown = ", ".join(unmatched[:5]) + (" ..." if len(unmatched) > 5 else "")
        typer.secho(f"warning: {len(unmatched)} predictions match no selected sample ({shown})", fg="yellow", err=True)
    results_path, summary_path = write_evaluation(out, results, summary)
    typer.echo(summary_table(summary))
    typer.echo(f"wrote {results_path} and {summary_path}")
