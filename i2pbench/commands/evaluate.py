"""`i2pbench evaluate --data DATA --predictions PRED.parquet --out DIR [evaluation options]`."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer

# The evaluation options `evaluate` and `score` share; None = the default (evaluate) or the run's value (score).
EVALUATION_OPTIONS = {
    "rr_threshold": typer.Option(None, "--rr-threshold", help="RR: RMSE below this many metres counts as registered (default 0.05)."),
    "rr_threshold_for": typer.Option(None, "--rr-threshold-for", help="Per-dataset RR threshold, DATASET=METRES (repeatable), e.g. 7scenes=0.025."),
    "rr_threshold_method": typer.Option(None, "--rr-threshold-method", help="Per-method-row RR threshold, LABEL=METRES (repeatable), e.g. lcd=0.3; over every other threshold."),
    "rr_rule": typer.Option(None, "--rr-rule", help="RR variant: 'rmse' (RMSE below the threshold; 2D3D-MATR, default) or 'rte_rre' (RTE and RRE below --rr-rte / --rr-rre; KITTI methods)."),
    "rr_rte": typer.Option(None, "--rr-rte", help="--rr-rule rte_rre: RTE below this many metres (default 2)."),
    "rr_rre": typer.Option(None, "--rr-rre", help="--rr-rule rte_rre: RRE below this many degrees (default 5)."),
    "rre": typer.Option(None, "--rre", help="RRE variant: 'geodesic' (2D3D-MATR, default) or 'euler_sum' (sum of absolute Euler angles; DeepI2P/CorrI2P)."),
    "rte": typer.Option(None, "--rte", help="RTE variant: 'camera_centre' (distance between the camera centres, the same in any cloud frame; default) or 'cloud_origin' (2D3D-MATR's ||t_gt - t_est||, which depends on the cloud's frame)."),
    "averaging": typer.Option(None, "--averaging", help="Dataset and overall values: 'scene_then_dataset' (means over scenes; 2D3D-MATR, default) or 'pairs' (means over all pairs)."),
    "ir_radius": typer.Option(None, "--ir-radius", help="IR: 3D acceptance radius in metres (default 0.05)."),
    "ir_px_radius": typer.Option(None, "--ir-px-radius", help="IR_px: reprojection acceptance radius in pixels (default 8)."),
    "fmr_threshold": typer.Option(None, "--fmr-threshold", help="FMR: a sample counts when IR >= this (default 0.1)."),
    "pnp": typer.Option(None, "--pnp", help="Pose from correspondences: 'reference' (P3P RANSAC, 50000 it, 8 px; default), 'fast' (USAC MAGSAC + refinement) or 'scored' (fast, best-scored sampled first)."),
    "pnp_refine": typer.Option(None, "--pnp-refine/--no-pnp-refine", help="Force LM refinement on the inliers on or off (default: the setting's)."),
    "seed": typer.Option(None, "--seed", help="Seed of RANSAC (combined with each sample id) and of the bootstrap (default 0)."),
    "bootstrap": typer.Option(None, "--bootstrap", help="Bootstrap resamples for the RR/IR intervals (0 = none; default 1000)."),
}
# option name -> EvalConfig field
_FIELDS = {
    "rr_threshold": "rr_threshold", "ir_radius": "ir_radius_m", "ir_px_radius": "ir_px_radius", "fmr_threshold": "fmr_threshold",
    "pnp": "pnp_setting", "pnp_refine": "pnp_refine", "seed": "seed", "bootstrap": "bootstrap_samples",
    "rr_rule": "rr_definition", "rr_rte": "rr_rte_m", "rr_rre": "rr_rre_deg", "rre": "rre_definition", "rte": "rte_definition", "averaging": "averaging",
}  # fmt: skip
# option name -> (EvalConfig field, what the key of NAME=METRES names) of the repeatable threshold options
_THRESHOLD_FIELDS = {"rr_threshold_for": ("rr_threshold_by_dataset", "DATASET"), "rr_threshold_method": ("rr_threshold_by_method", "LABEL")}


def _thresholds(pairs: list[str], key: str, option: str) -> dict[str, float]:
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            out[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise typer.BadParameter(f"expected {key}=METRES, got {pair!r}", param_hint=option)
    return out


def evaluation_overrides(options: dict[str, Any]) -> dict[str, Any]:
    """The EvalConfig fields the given evaluation options set (options left at None are not set)."""
    out = {field: options[name] for name, field in _FIELDS.items() if options.get(name) is not None}
    for name, (field, key) in _THRESHOLD_FIELDS.items():
        if options.get(name):
            out[field] = _thresholds(options[name], key, "--" + name.replace("_", "-"))
    return out


def main(
    data: Path = typer.Option(..., "--data", help="Data root (`DATA/<dataset>/<scene>/part-*.parquet`)."),
    predictions: Path = typer.Option(..., "--predictions", help="Predictions file (Parquet, format_version 1)."),
    out: Path = typer.Option(..., "--out", help="Folder for results.parquet and summary.json."),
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
    dataset: Optional[list[str]] = typer.Option(None, "--dataset", help="Only this dataset (repeatable)."),
    scene: Optional[list[str]] = typer.Option(None, "--scene", help="Only this scene, NAME or DATASET/NAME (repeatable)."),
    split: Optional[list[str]] = typer.Option(None, "--split", help="Only this split: train, val or test (repeatable)."),
    label: Optional[str] = typer.Option(None, "--label", help="The method row label these predictions are of (what --rr-threshold-method LABEL=METRES matches)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Score an outside method's predictions file against a dataset.

    Writes DIR/results.parquet (one row per sample) and DIR/summary.json (overall, per dataset, per
    scene, with metric definitions) and prints the table. Samples missing from the predictions count as
    failed registrations."""
    from ..errors import NotFoundError
    from ..evaluate import EvalConfig
    from ..scoring import evaluate_data, write_evaluation
    from ..summary import summary_table

    config = EvalConfig.from_dict(evaluation_overrides(locals()))
    results, summary, unmatched = evaluate_data(data, predictions, config, datasets=dataset, scenes=scene, splits=split, progress=progress, method=label)
    if results.empty:
        raise NotFoundError(f"no samples selected under {data}")
    if unmatched:
        shown = ", ".join(unmatched[:5]) + (" ..." if len(unmatched) > 5 else "")
        typer.secho(f"warning: {len(unmatched)} predictions match no selected sample ({shown})", fg="yellow", err=True)
    results_path, summary_path = write_evaluation(out, results, summary)
    typer.echo(summary_table(summary))
    typer.echo(f"wrote {results_path} and {summary_path}")
