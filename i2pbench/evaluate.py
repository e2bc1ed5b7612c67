"""Scoring I2P predictions: one row of metrics per sample.

Used by `i2pbench evaluate`, by the benchmark's scoring stage (`i2pbench.scoring`) and by tests:
- `pose_of(prediction, K, config)` -> the pose a prediction is scored with (its own, or PnP-RANSAC);
- `score_sample(sample, prediction, config, pose=None, method=None)` -> one results row (dict);
- `score_predictions(samples, predictions, config)` -> results DataFrame.
Metric definitions follow 2D3D-MATR by default (docs/metrics.md, REFERENCE.md section 2); `EvalConfig` selects the
named variants other papers use (Euler-sum RRE, RR on RTE and RRE, pair means, per-method RR thresholds);
`definitions(config)` names the ones in force.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
from tqdm import tqdm

import cv2

from .config import check_choice, from_mapping
from .errors import DataError
from .geometry import is_rigid, seed_for
from .metrics import (
    edge_precision,
    euler_sum_error_deg,
    inlier_ratio_3d,
    inlier_ratio_depth_only,
    inlier_ratio_px,
    metric_scale,
    registration_rmse,
    rotation_error_deg,
    camera_centre_error,
    translation_error,
)
from .pose import SETTINGS, PoseConfig, estimate_pose
from .predictions import ANSWER_STATUSES, Prediction
from .sample import Sample
from .store import parameters_key

# Per-sample status: `ok` = a pose was given or estimated and scored; the others are failed registrations (RR = 0).
STATUSES = {
    "ok": "a pose was given or estimated and scored",
    **{k: v for k, v in ANSWER_STATUSES.items() if k != "ok"},
    "too_few": "no pose given and fewer correspondences than PnP needs",
    "failed_pose": "PnP-RANSAC found no pose from the correspondences",
    "invalid_pose": "the given T_cam_from_cloud is not a rigid transform",
}
RESULT_COLUMNS = [
    "sample_id", "dataset", "scene", "split", "IR", "IR_depth", "IR_px", "FMR", "FMR_px", "RR", "RMSE", "RRE", "RRE_euler", "RTE",
    "n_corr", "IR_no_depth_share", "edge_precision", "n_pnp_inliers", "pose_source", "status", "message", "rr_threshold", "runtime_s",
]  # fmt: skip
SCENE_MEAN_METRICS = ("IR", "IR_depth", "IR_px", "FMR", "FMR_px", "RR", "IR_no_depth_share", "edge_precision")
# The metric variants (EvalConfig fields) and what each value means; the first value of each is MATR's,
# except RTE's: MATR's ||t_gt - t_est|| is measured where its clouds lie (a fragment in a camera near the
# image's); the suite stores clouds in world or random frames, where the same formula adds a lever arm.
RRE_DEFINITIONS = {
    "geodesic": "the geodesic angle arccos((trace(R_est^T R_gt) - 1) / 2) (2D3D-MATR)",
    "euler_sum": "the sum of the absolute Euler angles ('xzy', degrees) of R_est^T R_gt (DeepI2P/CorrI2P/CoFiI2P)",
}
RR_DEFINITIONS = {"rmse": "RMSE below a threshold (2D3D-MATR)", "rte_rre": "RTE and RRE both below thresholds (KITTI methods, e.g. CorrI2P)"}
RTE_DEFINITIONS = {
    "camera_centre": "the distance between the camera centres, ||R_gt^T t_gt - R_est^T t_est|| (the same in any cloud frame)",
    "cloud_origin": "||t_gt - t_est||, 2D3D-MATR's formula (the cloud origin's displacement in the camera: it grows with the origin's distance from the camera)",
}
AVERAGINGS = {"scene_then_dataset": "means over scenes, each scene a mean over its samples (2D3D-MATR)", "pairs": "means over all pairs (samples) of the block"}


@dataclass
class EvalConfig:
    """Thresholds, metric variants and pose-estimation settings of an evaluation. Unknown keys in
    `from_dict` are errors. The variants (`rre_definition`, `rr_definition`, `averaging`,
    `rr_threshold_by_method`) default to 2D3D-MATR's definitions; `rte_definition` defaults to the
    camera-centre distance, which does not depend on the frame the cloud is stored in."""

    rr_threshold: float = 0.05  # metres, RMSE below it = registered (rr_definition "rmse")
    rr_threshold_by_dataset: dict[str, float] = field(default_factory=dict)  # per-dataset override
    rr_threshold_by_method: dict[str, float] = field(default_factory=dict)  # method row label -> metres, over all else
    rre_definition: Literal["geodesic", "euler_sum"] = "geodesic"  # what the RRE of summaries and RR means
    rte_definition: Literal["camera_centre", "cloud_origin"] = "camera_centre"  # what RTE (and rule "rte_rre") measures
    rr_definition: Literal["rmse", "rte_rre"] = "rmse"  # registered = RMSE < threshold, or RTE and RRE below theirs
    rr_rte_m: float = 2.0  # rr_definition "rte_rre": RTE below this many metres ...
    rr_rre_deg: float = 5.0  # ... and RRE below this many degrees
    averaging: Literal["scene_then_dataset", "pairs"] = "scene_then_dataset"  # dataset and overall blocks
    ir_radius_m: float = 0.05  # 3D acceptance radius of IR
    ir_depth_limit_m: float = 6.0  # IR: a pixel whose depth is beyond this is an outlier (2D3D-MATR: 6 m)
    ir_px_radius: float = 8.0  # pixel acceptance radius of IR_px
    fmr_threshold: float = 0.1  # FMR = IR >= this
    min_correspondences: int = 4  # fewer (and no pose given) = failed registration
    pnp_setting: str = "reference"  # `reference` (P3P RANSAC, MATR), `fast` (USAC MAGSAC + refine) or `scored` (fast, score-ordered PROSAC)
    pnp_refine: bool | None = None  # None = the setting's default (reference: no, fast: yes)
    seed: int = 0  # RANSAC seed (combined with each sample id) and bootstrap seed
    bootstrap_samples: int = 1000
    ci_level: float = 0.95

    def __post_init__(self) -> None:
        if self.pnp_setting not in SETTINGS:
            raise ValueError(f"pnp_setting must be one of {SETTINGS}, got {self.pnp_setting!r}")
        for name, choices in (("rre_definition", RRE_DEFINITIONS), ("rte_definition", RTE_DEFINITIONS), ("rr_definition", RR_DEFINITIONS), ("averaging", AVERAGINGS)):
            check_choice(name, getattr(self, name), tuple(choices))
        for name in ("rr_threshold", "ir_radius_m", "ir_px_radius", "ir_depth_limit_m", "rr_rte_m", "rr_rre_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("rr_threshold_by_dataset", "rr_threshold_by_method"):
            bad = {k: v for k, v in getattr(self, name).items() if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0}
            if bad:
                raise ValueError(f"{name}: thresholds must be positive numbers of metres, got {bad}")
        if not 0 < self.ci_level < 1 or self.bootstrap_samples < 0:
            raise ValueError("ci_level must be in (0, 1) and bootstrap_samples >= 0")
        self.pose_config()  # validates min_correspondences

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "EvalConfig":
        """An EvalConfig from a mapping (e.g. a protocol's TOML table); an unknown key is an error naming it."""
        return from_mapping(cls, values, "evaluation settings")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def rr_threshold_for(self, dataset: str, method: str | None = None) -> float:
        """The metres threshold of RR for a method row on a dataset: the method's override, else (rule
        "rmse") the dataset's override or `rr_threshold`, (rule "rte_rre") `rr_rte_m`."""
        if method is not None and method in self.rr_threshold_by_method:
            return float(self.rr_threshold_by_method[method])
        if self.rr_definition == "rte_rre":
            return float(self.rr_rte_m)
        return float(self.rr_threshold_by_dataset.get(dataset, self.rr_threshold))

    @property
    def rre_column(self) -> str:
        """The per-sample column holding the RRE in force (`RRE`, MATR's geodesic angle, or `RRE_euler`)."""
        return "RRE_euler" if self.rre_definition == "euler_sum" else "RRE"

    def pose_config(self) -> PoseConfig:
        """The PnP-RANSAC configuration this evaluation estimates poses with."""
        overrides: dict[str, Any] = {"min_correspondences": self.min_correspondences}
        if self.pnp_refine is not None:
            overrides["refine"] = self.pnp_refine
        return PoseConfig.preset(self.pnp_setting, **overrides)

    def pose_key(self) -> str:
        """A hash of everything that decides an estimated pose (PnP settings, seed, OpenCV version): stored
        poses are reused by any evaluation with the same key."""
        return parameters_key({"pose": asdict(self.pose_config()), "seed": self.seed, "opencv": cv2.__version__})


@dataclass
class PoseRecord:
    """The pose a prediction is scored with: `source` `given` (the method's own) or `estimated` (PnP on its
    correspondences); `status` `ok`, `invalid_pose`, `too_few` or `failed_pose`; PnP `seconds`."""

    source: str
    T: np.ndarray | None
    status: str = "ok"
    message: str = ""
    n_inliers: int = -1
    seconds: float = 0.0


def pose_of(prediction: Prediction, K: np.ndarray, config: EvalConfig) -> PoseRecord:
    """The pose a (answered) prediction is scored with: its own when it gives one (checked rigid), else
    PnP-RANSAC on its correspondences seeded by the sample id (`estimate_pose`)."""
    if prediction.T_cam_from_cloud is not None:
        T = prediction.T_cam_from_cloud
        if not is_rigid(T, tol=1e-3):
            return PoseRecord("given", None, "invalid_pose", "given T_cam_from_cloud is not rigid")
        return PoseRecord("given", T)
    pose_config = config.pose_config()
    n = len(prediction.pixels)
    if n < pose_config.min_correspondences:
        return PoseRecord("estimated", None, "too_few", f"{n} correspondences < {pose_config.min_correspondences}")
    start = time.perf_counter()
    result = estimate_pose(prediction.pixels, prediction.points, K, seed=seed_for(prediction.sample_id, config.seed), config=pose_config, scores=prediction.scores)
    seconds = time.perf_counter() - start
    if not result.success:
        return PoseRecord("estimated", None, "failed_pose", result.message, result.n_inliers, seconds)
    return PoseRecord("estimated", result.T, "ok", "", result.n_inliers, seconds)


def check_ground_truth(sample: Sample) -> None:
    """DataError naming the sample when its GT pose cannot be scored against (non-finite or not rigid)."""
    T = np.asarray(sample.T_cam_from_cloud, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all() or not is_rigid(T, tol=1e-3):
        raise DataError(f"sample {sample.sample_id}: its ground-truth T_cam_from_cloud is not a finite rigid transform (the data is at fault, not the method; `i2pbench validate` finds such samples)")


def _base_row(sample: Sample, config: EvalConfig, method: str | None) -> dict[str, Any]:
    nan = float("nan")
    return {
        "sample_id": sample.sample_id, "dataset": sample.dataset, "scene": sample.scene, "split": sample.split,
        "IR": nan, "IR_depth": nan, "IR_px": nan, "FMR": nan, "FMR_px": nan, "RR": 0.0, "RMSE": nan, "RRE": nan,
        "RRE_euler": nan, "RTE": nan, "n_corr": 0, "IR_no_depth_share": nan, "edge_precision": nan, "n_pnp_inliers": -1, "pose_source": "none",
        "status": "", "message": "", "rr_threshold": config.rr_threshold_for(sample.dataset, method), "runtime_s": nan,
    }  # fmt: skip


def _at_least(value: float, threshold: float) -> float:
    return float(value >= threshold) if math.isfinite(value) else float("nan")


def _correspondence_metrics(row: dict[str, Any], sample: Sample, pixels: np.ndarray, points: np.ndarray, config: EvalConfig) -> None:
    """IR (MATR), IR_depth and its no-depth share, IR_px, FMR and FMR_px of the correspondences, into `row`."""
    K, T_gt, scale = sample.intrinsics, sample.T_cam_from_cloud, metric_scale(sample)
    if sample.depth is not None:
        depth_m = sample.depth_m
        row["IR"] = inlier_ratio_3d(pixels, points, depth_m, K, T_gt, config.ir_radius_m, scale, config.ir_depth_limit_m)
        row["IR_depth"], row["IR_no_depth_share"] = inlier_ratio_depth_only(pixels, points, depth_m, K, T_gt, config.ir_radius_m, scale)
    row["IR_px"] = inlier_ratio_px(pixels, points, K, T_gt, config.ir_px_radius, sample.width, sample.height)
    row["FMR"] = _at_least(row["IR"], config.fmr_threshold)
    row["FMR_px"] = _at_least(row["IR_px"], config.fmr_threshold)


def _zero_correspondence_metrics(row: dict[str, Any], sample: Sample) -> None:
    """A sample answered with nothing matched scores IR = IR_px = FMR = 0 (IR stays NaN without depth)."""
    if sample.depth is not None:
        row["IR"], row["FMR"] = 0.0, 0.0
    row["IR_px"], row["FMR_px"] = 0.0, 0.0


def _pose_metrics(row: dict[str, Any], sample: Sample, T_est: np.ndarray, config: EvalConfig) -> None:
    """RMSE, both RREs and the RTE in force of an estimated pose, and RR by the rule in force (`rr_threshold` is the
    row's metres threshold: on RMSE, or on RTE beside `rr_rre_deg` on the RRE in force)."""
    scale = metric_scale(sample)
    T_gt = sample.T_cam_from_cloud
    row["RMSE"] = registration_rmse(sample.points, T_gt, T_est, scale)
    row["RRE"] = rotation_error_deg(T_gt, T_est)
    row["RRE_euler"] = euler_sum_error_deg(T_gt, T_est)
    rte = camera_centre_error if config.rte_definition == "camera_centre" else translation_error
    row["RTE"] = rte(T_gt, T_est, scale)
    if config.rr_definition == "rte_rre":
        row["RR"] = float(row["RTE"] < row["rr_threshold"] and row[config.rre_column] < config.rr_rre_deg)
    else:
        row["RR"] = float(row["RMSE"] < row["rr_threshold"])


def score_sample(sample: Sample, prediction: Prediction | None, config: EvalConfig, pose: PoseRecord | None = None, method: str | None = None) -> dict[str, Any]:
    """The results row of one sample (of the method row `method`, whose RR threshold
    `rr_threshold_by_method` may set). No prediction, or one whose status is not `ok`, is a failed
    registration with IR = IR_px = 0. Otherwise: correspondence metrics, then pose metrics from `pose`
    (computed by `pose_of` when not given, e.g. from a cache). Without correspondences IR/IR_px/FMR are
    NaN when a pose is given (a pose-only method) and 0 otherwise. `runtime_s` is the prediction's
    runtime plus the PnP seconds; `time_<stage>_s` are its timings and `time_pose_s`."""
    check_ground_truth(sample)
    row = _base_row(sample, config, method)
    if prediction is None or prediction.status != "ok":
        _zero_correspondence_metrics(row, sample)
        row["status"] = "missing" if prediction is None else prediction.status
        row["message"] = "no prediction for this sample" if prediction is None else prediction.message
        return row
    pixels, points = prediction.pixels.astype(np.float64), prediction.points.astype(np.float64)
    row["n_corr"] = len(pixels)
    if prediction.edges is not None and sample.edges is not None:
        row["edge_precision"] = edge_precision(prediction.edges, sample.edges)
    if len(pixels):
        _correspondence_metrics(row, sample, pixels, points, config)
    elif prediction.T_cam_from_cloud is None:
        _zero_correspondence_metrics(row, sample)
    pose = pose or pose_of(prediction, sample.intrinsics, config)
    row["pose_source"], row["n_pnp_inliers"] = pose.source, pose.n_inliers
    row.update({f"time_{stage}_s": float(seconds) for stage, seconds in prediction.timings.items()})
    if pose.source == "estimated":
        row["time_pose_s"] = pose.seconds
    if prediction.runtime_s is not None:
        row["runtime_s"] = float(prediction.runtime_s) + (pose.seconds if pose.source == "estimated" else 0.0)
    if pose.status != "ok":
        row["status"], row["message"] = pose.status, pose.message
        return row
    _pose_metrics(row, sample, pose.T, config)
    row["status"] = "ok"
    return row


def results_frame(rows: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame with RESULT_COLUMNS first (extra keys kept after them), sorted by sample id."""
    frame = pd.DataFrame(list(rows))
    if frame.empty:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in RESULT_COLUMNS})
    extras = [c for c in frame.columns if c not in RESULT_COLUMNS]
    return frame[RESULT_COLUMNS + extras].sort_values("sample_id", kind="stable").reset_index(drop=True)


def score_predictions(samples: Iterable[Sample], predictions: Mapping[str, Prediction], config: EvalConfig, progress: bool = False, method: str | None = None) -> pd.DataFrame:
    """Results of every sample against `predictions` (sample id -> `Prediction`) of the method row
    `method`; a sample without a prediction counts as a failed registration (`missing`)."""
    rows = [score_sample(sample, predictions.get(sample.sample_id), config, method=method) for sample in tqdm(samples, desc="scoring", unit="sample", disable=not progress)]
    return results_frame(rows)


def variant_text(config: EvalConfig) -> str:
    """One sentence naming the metric variant in force: MATR's definitions, or each field that departs
    from them (`rre_definition`, `rte_definition`, `rr_definition`, `averaging`, `rr_threshold_by_method`)."""
    changed = []
    if config.rre_definition != "geodesic":
        changed.append(f"rre_definition = {config.rre_definition} (RRE: {RRE_DEFINITIONS[config.rre_definition]})")
    if config.rte_definition != "camera_centre":
        changed.append(f"rte_definition = {config.rte_definition} (RTE: {RTE_DEFINITIONS[config.rte_definition]})")
    if config.rr_definition != "rmse":
        changed.append(f"rr_definition = {config.rr_definition} (RR: {RR_DEFINITIONS[config.rr_definition]}, RTE < {config.rr_rte_m} m and RRE < {config.rr_rre_deg} deg)")
    if config.averaging != "scene_then_dataset":
        changed.append(f"averaging = {config.averaging} (dataset and overall values: {AVERAGINGS[config.averaging]})")
    if config.rr_threshold_by_method:
        changed.append(f"rr_threshold_by_method = {config.rr_threshold_by_method} (metres, per method row)")
    if not changed:
        return "2D3D-MATR definitions (RRE geodesic, RR on RMSE, scene-then-dataset means, one RR threshold for every method), RTE between camera centres."
    return "Not the default (2D3D-MATR's, RTE between camera centres): " + "; ".join(changed) + "."


def _rr_definition(config: EvalConfig) -> str:
    by_method = f"; per method row: {config.rr_threshold_by_method} m" if config.rr_threshold_by_method else ""
    if config.rr_definition == "rte_rre":
        return f"Registration recall (rr_definition 'rte_rre'): 1 if RTE < {config.rr_rte_m} m{by_method} and RRE < {config.rr_rre_deg} deg (RRE as defined under RRE; the RMSE thresholds rr_threshold and rr_threshold_by_dataset are not used)"
    per_dataset = f" (per dataset: {config.rr_threshold_by_dataset})" if config.rr_threshold_by_dataset else ""
    return f"Registration recall (rr_definition 'rmse', 2D3D-MATR): 1 if RMSE < {config.rr_threshold} m{per_dataset}{by_method}"


def _averaging(config: EvalConfig) -> str:
    if config.averaging == "pairs":
        return "Averaging 'pairs': scene blocks are means over the scene's samples; dataset and overall blocks are means over ALL their samples (pairs), not over scenes (RRE/RTE over the registered ones); *_pairs keys: the same means."
    return "Averaging 'scene_then_dataset' (2D3D-MATR): scene blocks are means over the scene's samples; dataset and overall blocks are means over scenes (a scene with no value for a metric, e.g. no registered pair for RRE, is left out); *_pairs keys: means over all samples of the block."


def definitions(config: EvalConfig) -> dict[str, str]:
    """Text definition of every reported metric with the thresholds and the metric variant in force
    (written to summary.json; reports print them in their captions)."""
    pose = config.pose_config()
    geodesic = "arccos((trace(R_est^T R_gt) - 1) / 2) in degrees (both rotations projected onto SO(3) first)"
    rre = (
        f"Relative rotation error (rre_definition 'euler_sum'): {RRE_DEFINITIONS['euler_sum']}; the per-sample column RRE_euler (column RRE keeps MATR's geodesic {geodesic})"
        if config.rre_definition == "euler_sum"
        else f"Relative rotation error (rre_definition 'geodesic', 2D3D-MATR): {geodesic}; the per-sample column RRE (RRE_euler: the Euler-angle sum)"
    )
    statistic = "pair-mean" if config.averaging == "pairs" else "scene-mean"
    resampled = "all samples of the block as one group" if config.averaging == "pairs" else "samples within each scene"
    return {
        "variant": variant_text(config),
        "IR": f"Inlier ratio (2D3D-MATR): each predicted pixel is lifted to 3D with the image's own GT depth at its nearest pixel, each predicted cloud point is moved into the camera by the GT pose; inlier if their distance < {config.ir_radius_m} m; the ratio is over ALL correspondences, so a pixel outside the image, without depth or with depth beyond {config.ir_depth_limit_m} m is an outlier. NaN for samples without depth.",
        "IR_depth": "Depth-only inlier ratio (not MATR's): as IR but over only the correspondences whose pixel is in the image with depth (any depth); the share left out is IR_no_depth_share.",
        "IR_px": f"Pixel inlier ratio: share of ALL correspondences whose pixel lies in the image and whose cloud point, projected with the GT pose, lands within {config.ir_px_radius} px of it (the IR of samples without depth, e.g. KITTI).",
        "edge_precision": "Edge precision (Hg-I2P's MP-mining ablation): the share of a sample's predicted heterogeneous edges (Prediction.edges, in the sample's seg2d / seg3d ids) that are GT edges (IoU > 0 of the 2D segment and the 3D segment projected with the GT pose); NaN for a sample without predicted edges or GT edges (left out of means), averaged as IR.",
        "FMR": f"Feature matching recall: 1 if IR >= {config.fmr_threshold} (FMR_px: the same on IR_px).",
        "RMSE": "sqrt(mean over ALL cloud points p of ||T_gt p - T_est p||^2), metres (cloud_scale undone); block values average the pairs with a pose.",
        "RR": f"{_rr_definition(config)}; a failed registration (missing prediction, fewer than {config.min_correspondences} correspondences without a given pose, PnP failure, invalid pose) counts 0.",
        "RRE": f"{rre}; averaged over registered pairs (RR = 1) only; RRE_all: over all pairs with a pose.",
        "RTE": f"Relative translation error (rte_definition '{config.rte_definition}'): {RTE_DEFINITIONS[config.rte_definition]}, in metres, averaged over registered pairs only; RTE_all: over all pairs with a pose.",
        "pose": f"When a prediction gives no pose: cv2.solvePnPRansac, setting '{pose.setting}' ({'P3P minimal solver' if pose.setting == 'reference' else 'USAC, MAGSAC++ score'}), {pose.iterations} iterations, {pose.reprojection_px} px, confidence {pose.confidence}, LM refinement on inliers: {pose.refine}; seeded per sample from seed {config.seed}.",
        "no_correspondences": "A sample answered with neither correspondences nor a pose, or missing from the predictions, has IR = IR_px = FMR = 0; a pose-only answer has them NaN (left out of means).",
        "averaging": _averaging(config),
        "ci": f"RR_ci, IR_ci, IR_px_ci: {int(config.ci_level * 100)}% percentile intervals of the block's {statistic} statistic from {config.bootstrap_samples} bootstrap resamples of {resampled} (seed {config.seed}).",
        "n_failed": "Samples whose status is not 'ok' (no pose could be scored). Statuses: " + "; ".join(f"{k}: {v}" for k, v in STATUSES.items()),
    }
