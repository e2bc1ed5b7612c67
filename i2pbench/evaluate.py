"""Scoring I2P predictions: one row of metrics per sample, then scene -> dataset -> overall summaries.

Used by `i2pbench evaluate` and by the benchmark runner:
- `score_sample(sample, pixels, points, T_est, config)` -> one results row (dict);
- `unanswered_row(sample, config, status, message)` -> the row of a sample with no usable prediction;
- `score_predictions(samples, predictions, config)` -> results DataFrame;
- `summarize(results, config)` -> the summary dict written to summary.json.
Metric definitions follow 2D3D-MATR (REFERENCE.md section 2); `definitions(config)` names them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from .geometry import is_rigid, seed_for
from .metrics import (
    inlier_ratio_3d,
    inlier_ratio_px,
    metric_scale,
    registration_rmse,
    rotation_error_deg,
    translation_error,
)
from .config import from_mapping
from .pose import SETTINGS, PoseConfig, estimate_pose
from .sample import Sample

# Per-sample status: `ok` = a pose was scored; the others are failed registrations (RR = 0).
STATUSES = {
    "ok": "a pose was given or estimated and scored",
    "missing": "the predictions file has no row for the sample",
    "too_few": "no pose given and fewer correspondences than PnP needs",
    "failed_pose": "PnP-RANSAC found no pose from the correspondences",
    "invalid_pose": "the given T_cam_from_cloud is not a rigid transform",
    "method_error": "the method raised on this sample (benchmark runner)",
}
RESULT_COLUMNS = [
    "sample_id", "dataset", "scene", "split", "IR", "IR_px", "FMR", "FMR_px", "RR", "RMSE", "RRE", "RTE",
    "n_corr", "IR_no_depth_share", "n_pnp_inliers", "pose_source", "status", "message", "rr_threshold", "runtime_s",
]
SCENE_MEAN_METRICS = ("IR", "IR_px", "FMR", "FMR_px", "RR", "IR_no_depth_share")


@dataclass
class EvalConfig:
    """Thresholds and pose-estimation settings of an evaluation. Unknown keys in `from_dict` are errors."""

    rr_threshold: float = 0.05  # metres, RMSE below it = registered
    rr_threshold_by_dataset: dict[str, float] = field(default_factory=dict)  # per-dataset override
    ir_radius_m: float = 0.05  # 3D acceptance radius of IR
    ir_px_radius: float = 8.0  # pixel acceptance radius of IR_px
    fmr_threshold: float = 0.1  # FMR = IR >= this
    min_correspondences: int = 4  # fewer (and no pose given) = failed registration
    pnp_setting: str = "reference"  # `reference` (P3P RANSAC, MATR) or `fast` (USAC MAGSAC + refine)
    pnp_refine: bool | None = None  # None = the setting's default (reference: no, fast: yes)
    seed: int = 0  # RANSAC seed (combined with each sample id) and bootstrap seed
    bootstrap_samples: int = 1000
    ci_level: float = 0.95

    def __post_init__(self) -> None:
        if self.pnp_setting not in SETTINGS:
            raise ValueError(f"pnp_setting must be one of {SETTINGS}, got {self.pnp_setting!r}")
        for name in ("rr_threshold", "ir_radius_m", "ir_px_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.ci_level < 1 or self.bootstrap_samples < 0:
            raise ValueError("ci_level must be in (0, 1) and bootstrap_samples >= 0")
        self.pose_config()  # validates min_correspondences

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "EvalConfig":
        """An EvalConfig from a mapping (e.g. a protocol's TOML table); an unknown key is an error naming it."""
        return from_mapping(cls, values, "evaluation settings")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def rr_threshold_for(self, dataset: str) -> float:
        """The RMSE threshold of RR for a dataset (its override, else `rr_threshold`)."""
        return float(self.rr_threshold_by_dataset.get(dataset, self.rr_threshold))

    def pose_config(self) -> PoseConfig:
        """The PnP-RANSAC configuration this evaluation estimates poses with."""
        overrides: dict[str, Any] = {"min_correspondences": self.min_correspondences}
        if self.pnp_refine is not None:
            overrides["refine"] = self.pnp_refine
        return PoseConfig.preset(self.pnp_setting, **overrides)


def _nan_if_none(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def _at_least(value: float, threshold: float) -> float:
    return float(value >= threshold) if math.isfinite(value) else float("nan")


def _base_row(sample: Sample, config: EvalConfig, runtime_s: float | None) -> dict[str, Any]:
    nan = float("nan")
    return {
        "sample_id": sample.sample_id, "dataset": sample.dataset, "scene": sample.scene, "split": sample.split,
        "IR": nan, "IR_px": nan, "FMR": nan, "FMR_px": nan, "RR": 0.0, "RMSE": nan, "RRE": nan, "RTE": nan,
        "n_corr": 0, "IR_no_depth_share": nan, "n_pnp_inliers": -1, "pose_source": "none",
        "status": "", "message": "", "rr_threshold": config.rr_threshold_for(sample.dataset),
        "runtime_s": _nan_if_none(runtime_s),
    }


def _correspondence_metrics(row: dict[str, Any], sample: Sample, pixels: np.ndarray, points: np.ndarray, config: EvalConfig) -> None:
    """IR, IR_px, FMR, FMR_px and the no-depth share of the correspondences, into `row`."""
    K, T_gt = sample.intrinsics, sample.T_cam_from_cloud
    if sample.depth is not None:
        row["IR"], row["IR_no_depth_share"] = inlier_ratio_3d(pixels, points, sample.depth_m, K, T_gt, config.ir_radius_m, metric_scale(sample))
    row["IR_px"] = inlier_ratio_px(pixels, points, K, T_gt, config.ir_px_radius)
    row["FMR"] = _at_least(row["IR"], config.fmr_threshold)
    row["FMR_px"] = _at_least(row["IR_px"], config.fmr_threshold)


def _zero_correspondence_metrics(row: dict[str, Any], sample: Sample) -> None:
    """A sample answered with nothing matched scores IR = IR_px = FMR = 0 (IR stays NaN without depth)."""
    if sample.depth is not None:
        row["IR"], row["FMR"] = 0.0, 0.0
    row["IR_px"], row["FMR_px"] = 0.0, 0.0


def _pose_metrics(row: dict[str, Any], sample: Sample, T_est: np.ndarray) -> None:
    scale = metric_scale(sample)
    T_gt = sample.T_cam_from_cloud
    row["RMSE"] = registration_rmse(sample.points, T_gt, T_est, scale)
    row["RRE"] = rotation_error_deg(T_gt, T_est)
    row["RTE"] = translation_error(T_gt, T_est, scale)
    row["RR"] = float(row["RMSE"] < row["rr_threshold"])


def score_sample(
    sample: Sample,
    pixels: np.ndarray | None,
    points: np.ndarray | None,
    T_est: np.ndarray | None,
    config: EvalConfig,
    runtime_s: float | None = None,
) -> dict[str, Any]:
    """The results row of one sample: correspondence metrics from (pixels, points) and pose metrics from
    `T_est`, or, when `T_est` is None, from the pose `estimate_pose` finds in the correspondences (seeded by
    the sample id). Without correspondences IR/IR_px/FMR are NaN when a pose is given (pose-only method)
    and 0 otherwise."""
    row = _base_row(sample, config, runtime_s)
    pixels = np.zeros((0, 2), np.float32) if pixels is None else np.asarray(pixels, np.float64).reshape(-1, 2)
    points = np.zeros((0, 3), np.float32) if points is None else np.asarray(points, np.float64).reshape(-1, 3)
    if len(pixels) != len(points):
        raise ValueError(f"sample {sample.sample_id}: {len(pixels)} pixels but {len(points)} points")
    row["n_corr"] = len(pixels)
    if len(pixels):
        _correspondence_metrics(row, sample, pixels, points, config)
    elif T_est is None:
        _zero_correspondence_metrics(row, sample)
    if T_est is not None:
        T_est = np.asarray(T_est, np.float64).reshape(4, 4)
        row["pose_source"] = "given"
        if not is_rigid(T_est, tol=1e-3):
            row["status"], row["message"] = "invalid_pose", "given T_cam_from_cloud is not rigid"
            return row
    else:
        pose_config = config.pose_config()
        if len(pixels) < pose_config.min_correspondences:
            row["status"], row["message"] = "too_few", f"{len(pixels)} correspondences < {pose_config.min_correspondences}"
            return row
        start = time.perf_counter()
        result = estimate_pose(pixels, points, sample.intrinsics, seed=seed_for(sample.sample_id, config.seed), config=pose_config)
        row["pose_source"], row["n_pnp_inliers"] = "estimated", result.n_inliers
        row["time_pose_s"] = time.perf_counter() - start  # PnP seconds (the benchmark runner's pose stage)
        if not result.success:
            row["status"], row["message"] = "failed_pose", result.message
            return row
        T_est = result.T
    _pose_metrics(row, sample, T_est)
    row["status"] = "ok"
    return row


def unanswered_row(sample: Sample, config: EvalConfig, status: str = "missing", message: str = "no prediction for this sample") -> dict[str, Any]:
    """The row of a sample without a usable prediction: a failed registration with IR = 0."""
    if status not in STATUSES or status == "ok":
        raise ValueError(f"status must be one of {sorted(set(STATUSES) - {'ok'})}, got {status!r}")
    row = _base_row(sample, config, None)
    _zero_correspondence_metrics(row, sample)
    row["status"], row["message"] = status, message
    return row


def results_frame(rows: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame with RESULT_COLUMNS first (extra keys kept after them), sorted by sample id."""
    frame = pd.DataFrame(list(rows))
    if frame.empty:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in RESULT_COLUMNS})
    extras = [c for c in frame.columns if c not in RESULT_COLUMNS]
    return frame[RESULT_COLUMNS + extras].sort_values("sample_id", kind="stable").reset_index(drop=True)


def score_predictions(samples: Iterable[Sample], predictions: Mapping[str, Any], config: EvalConfig, progress: bool = False) -> pd.DataFrame:
    """Results of every sample against `predictions` (sample id -> `predictions.Prediction`); a sample
    without a prediction counts as a failed registration (`missing`)."""
    rows = []
    for sample in tqdm(samples, desc="scoring", unit="sample", disable=not progress):
        pred = predictions.get(sample.sample_id)
        if pred is None:
            rows.append(unanswered_row(sample, config))
        else:
            rows.append(score_sample(sample, pred.pixels, pred.points, pred.T_cam_from_cloud, config, pred.runtime_s))
    return results_frame(rows)


# ---------------------------------------------------------------- aggregation


def _nanmean(values: pd.Series | np.ndarray) -> float:
    values = np.asarray(values, np.float64)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else float("nan")


def _pair_block(rows: pd.DataFrame) -> dict[str, Any]:
    """Means over the samples of one group (a scene, or all pairs of a block for the `_pairs` keys)."""
    registered = rows[rows["RR"] == 1]
    block: dict[str, Any] = {name: _nanmean(rows[name]) for name in SCENE_MEAN_METRICS}
    block.update(
        RMSE=_nanmean(rows["RMSE"]),
        RRE=_nanmean(registered["RRE"]),
        RTE=_nanmean(registered["RTE"]),
        RRE_all=_nanmean(rows["RRE"]),
        RTE_all=_nanmean(rows["RTE"]),
        runtime_s=_nanmean(rows["runtime_s"]),
    )
    return block


def _counts(rows: pd.DataFrame) -> dict[str, Any]:
    return {
        "n_samples": int(len(rows)),
        "n_failed": int((rows["status"] != "ok").sum()),
        "n_registered": int((rows["RR"] == 1).sum()),
        "status_counts": {k: int(v) for k, v in rows["status"].value_counts().sort_index().items()},
    }


def bootstrap_ci(groups: list[np.ndarray], n_boot: int, level: float, seed: int) -> list[float]:
    """Percentile interval of the mean over groups of each group's mean, resampling samples with
    replacement inside each group (NaNs dropped; groups left empty are left out)."""
    groups = [g[np.isfinite(g)] for g in (np.asarray(g, np.float64) for g in groups)]
    groups = [g for g in groups if len(g)]
    if not groups or n_boot == 0:
        return [float("nan"), float("nan")]
    rng = np.random.default_rng(seed)
    means = np.stack([g[rng.integers(0, len(g), (n_boot, len(g)))].mean(axis=1) for g in groups], axis=1)
    stat = means.mean(axis=1)
    alpha = (1 - level) / 2
    lo, hi = np.quantile(stat, [alpha, 1 - alpha])
    return [float(lo), float(hi)]


def _intervals(by_scene: list[pd.DataFrame], name: str, config: EvalConfig) -> dict[str, list[float]]:
    """`RR_ci`, `IR_ci`, `IR_px_ci` of a block from its scenes' rows, seeded by the block name."""
    return {
        f"{metric}_ci": bootstrap_ci([g[metric].to_numpy() for g in by_scene], config.bootstrap_samples, config.ci_level, seed_for(f"{name}:{metric}", config.seed))
        for metric in ("RR", "IR", "IR_px")
    }


def _thresholds_used(rows: pd.DataFrame) -> float | list[float]:
    """The RR threshold(s) the rows were scored with."""
    values = sorted({float(v) for v in rows["rr_threshold"]})
    return values[0] if len(values) == 1 else values


def _block(rows: pd.DataFrame, scene_blocks: list[dict[str, Any]], name: str, config: EvalConfig) -> dict[str, Any]:
    """A dataset or overall block: metrics as means over its scenes, plus pair means and intervals."""
    block: dict[str, Any] = {}
    for key in (*SCENE_MEAN_METRICS, "RMSE", "RRE", "RTE", "RRE_all", "RTE_all", "runtime_s"):
        block[key] = _nanmean(np.array([s[key] for s in scene_blocks], np.float64))
    block.update(_counts(rows))
    block["n_scenes"] = len(scene_blocks)
    block.update({f"{k}_pairs": v for k, v in _pair_block(rows).items() if k != "runtime_s"})
    block.update(_intervals([g for _, g in rows.groupby(["dataset", "scene"], sort=True)], name, config))
    block["rr_threshold"] = _thresholds_used(rows)
    return block


def summarize(results: pd.DataFrame, config: EvalConfig) -> dict[str, Any]:
    """`{"overall", "datasets", "scenes", "definitions", "config"}` from a results table. Scene blocks are
    means over their samples; dataset and overall blocks are means over scenes, with `*_pairs` means over
    samples; `RR_ci`, `IR_ci`, `IR_px_ci` are seeded stratified-bootstrap intervals of those scene means.
    Per-sample values (RR included) are used as scored; `config` gives the bootstrap and the definitions."""
    scenes: dict[str, dict[str, Any]] = {}
    for (dataset, scene), rows in results.groupby(["dataset", "scene"], sort=True):
        name = f"{dataset}/{scene}"
        scenes[name] = {**_pair_block(rows), **_counts(rows), **_intervals([rows], name, config), "dataset": dataset, "rr_threshold": _thresholds_used(rows)}
    datasets = {
        dataset: _block(rows, [b for b in scenes.values() if b["dataset"] == dataset], dataset, config)
        for dataset, rows in results.groupby("dataset", sort=True)
    }
    overall = _block(results, list(scenes.values()), "overall", config) if len(results) else _counts(results)
    return json_ready({"overall": overall, "datasets": datasets, "scenes": scenes, "definitions": definitions(config), "config": config.to_dict()})


def json_ready(value: Any) -> Any:
    """`value` with NaN/inf floats as None and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def definitions(config: EvalConfig) -> dict[str, str]:
    """Text definition of every reported metric with the thresholds in use (written to summary.json)."""
    rr = f"{config.rr_threshold} m" + (f" (per dataset: {config.rr_threshold_by_dataset})" if config.rr_threshold_by_dataset else "")
    pose = config.pose_config()
    return {
        "IR": f"Inlier ratio (2D3D-MATR): each predicted pixel is lifted to 3D with the image's own GT depth at its nearest pixel, each predicted cloud point is moved into the camera by the GT pose; inlier if their distance < {config.ir_radius_m} m. Correspondences at pixels without depth are left out (share in IR_no_depth_share); NaN for samples without depth.",
        "IR_px": f"Pixel inlier ratio: share of correspondences whose cloud point, projected with the GT pose, lands within {config.ir_px_radius} px of the predicted pixel (the IR of samples without depth, e.g. KITTI).",
        "FMR": f"Feature matching recall: 1 if IR >= {config.fmr_threshold} (FMR_px: the same on IR_px).",
        "RMSE": "sqrt(mean over ALL cloud points p of ||T_gt p - T_est p||^2), metres (cloud_scale undone); block values average the pairs with a pose.",
        "RR": f"Registration recall: 1 if RMSE < {rr}; a failed registration (missing prediction, fewer than {config.min_correspondences} correspondences without a given pose, PnP failure, invalid pose) counts 0.",
        "RRE": "Relative rotation error arccos((trace(R_est^T R_gt) - 1) / 2) in degrees (both rotations projected onto SO(3) first), averaged over registered pairs (RR = 1) only; RRE_all: over all pairs with a pose.",
        "RTE": "Relative translation error ||t_gt - t_est|| in metres, averaged over registered pairs only; RTE_all: over all pairs with a pose.",
        "pose": f"When a prediction gives no pose: cv2.solvePnPRansac, setting '{pose.setting}' ({'P3P minimal solver' if pose.setting == 'reference' else 'USAC, MAGSAC++ score'}), {pose.iterations} iterations, {pose.reprojection_px} px, confidence {pose.confidence}, LM refinement on inliers: {pose.refine}; seeded per sample from seed {config.seed}.",
        "no_correspondences": "A sample answered with neither correspondences nor a pose, or missing from the predictions, has IR = IR_px = FMR = 0; a pose-only answer has them NaN (left out of means).",
        "averaging": "Scene blocks: means over the scene's samples. Dataset and overall blocks: means over scenes (a scene with no value for a metric, e.g. no registered pair for RRE, is left out); *_pairs keys: means over all samples of the block.",
        "ci": f"RR_ci, IR_ci, IR_px_ci: {int(config.ci_level * 100)}% percentile intervals of the block's scene-mean statistic from {config.bootstrap_samples} bootstrap resamples of samples within each scene (seed {config.seed}).",
        "n_failed": "Samples whose status is not 'ok' (no pose could be scored). Statuses: " + "; ".join(f"{k}: {v}" for k, v in STATUSES.items()),
    }


# ---------------------------------------------------------------- files and terminal


def write_evaluation(out_dir: str | Path, results: pd.DataFrame, summary: dict[str, Any]) -> tuple[Path, Path]:
    """Write `results.parquet` and `summary.json` into `out_dir` (each atomically)."""
    from .store import write_frame_atomic, write_json_atomic

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results_path, summary_path = out_dir / "results.parquet", out_dir / "summary.json"
    write_frame_atomic(results_path, results)
    write_json_atomic(summary_path, summary)
    return results_path, summary_path


def format_cell(value: Any, digits: int = 3) -> str:
    """A summary value as a table cell: `-` for None, floats to `digits` decimals, lists element-wise."""
    if value is None:
        return "-"
    if isinstance(value, list):
        return "[" + ", ".join(format_cell(v, digits) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def summary_table(summary: dict[str, Any], tablefmt: str = "simple") -> str:
    """The terminal table: one row per scene, then per dataset (mean over its scenes), then overall."""
    from tabulate import tabulate

    keys = ("n_samples", "n_failed", "IR", "IR_px", "FMR", "RR", "RR_ci", "RMSE", "RRE", "RTE")
    digits = {"RMSE": 4, "RTE": 4, "RRE": 2}

    def cells(block: dict[str, Any]) -> list[str]:
        return [format_cell(block.get(k), digits.get(k, 3)) for k in keys]

    rows = [[name, *cells(block)] for name, block in summary["scenes"].items()]
    rows += [[f"{name} (mean of scenes)", *cells(block)] for name, block in summary["datasets"].items()]
    if summary["overall"].get("n_samples"):
        rows.append(["overall (mean of scenes)", *cells(summary["overall"])])
    level = int(round(100 * summary.get("config", {}).get("ci_level", 0.95)))
    headers = ["block", "n", "failed", "IR", "IR_px", "FMR", "RR", f"RR {level}% CI", "RMSE (m)", "RRE (deg)", "RTE (m)"]
    return tabulate(rows, headers=headers, tablefmt=tablefmt, disable_numparse=True)


def evaluate_data(
    data: str | Path,
    predictions_path: str | Path,
    config: EvalConfig,
    datasets=None,
    scenes=None,
    splits=None,
    progress: bool = False,
) -> tuple[pd.DataFrame, dict[str, Any], list[str]]:
    """Score a predictions file against the selected samples of a data root: (results, summary, ids of
    predictions that match no selected sample)."""
    from .predictions import read_predictions
    from .reader import SampleReader

    predictions = read_predictions(predictions_path)
    reader = SampleReader(data, datasets=datasets, scenes=scenes, splits=splits)
    results = score_predictions(reader, predictions, config, progress=progress)
    unmatched = sorted(set(predictions) - set(results["sample_id"]))
    return results, summarize(results, config), unmatched
