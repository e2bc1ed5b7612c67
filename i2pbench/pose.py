"""The one pose estimator every correspondence method is scored with: PnP inside RANSAC.

Settings:
- `reference` (as 2D3D-MATR): cv2.solvePnPRansac with SOLVEPNP_P3P minimal solver, 50000 iterations,
  8 px reprojection error, confidence 0.99 (OpenCV fits the final model on the inliers with EPnP);
  no extra refinement unless `refine` is set.
- `fast`: OpenCV USAC with the MAGSAC++ score (cv2.UsacParams), then Levenberg-Marquardt refinement of
  the reprojection error on the inliers.
- `scored`: `fast` with PROSAC sampling: minimal samples are drawn from the best-scored correspondences
  first (the method's `scores`, higher = more confident), widening to all of them; without scores it is `fast`.
Both are seeded (cv2.setRNGSeed, UsacParams.randomGeneratorState), so a rerun gives identical poses.
Degenerate input (too few, non-finite, collinear) returns a failed `PoseResult`, never raises.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from .config import check_known_keys
from .geometry import make_pose, project, transform

SETTINGS = ("reference", "fast", "scored")


@dataclass(frozen=True)
class PoseConfig:
    """PnP-RANSAC parameters; `PoseConfig.preset(name)` gives the named setting."""

    setting: str = "reference"
    iterations: int = 50000
    reprojection_px: float = 8.0
    confidence: float = 0.99
    refine: bool = False
    min_correspondences: int = 4

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise ValueError(f"pose setting must be one of {SETTINGS}, got {self.setting!r}")
        if self.iterations < 1 or self.reprojection_px <= 0 or not 0 < self.confidence < 1:
            raise ValueError(f"invalid pose config {self}")
        if self.min_correspondences < 4:
            raise ValueError("min_correspondences must be at least 4 (PnP needs 4 points)")

    @classmethod
    def preset(cls, setting: str, **overrides: Any) -> "PoseConfig":
        """The named setting (`reference` or `fast`) with optional field overrides (unknown key -> error)."""
        base = {"reference": cls(), "fast": cls(setting="fast", iterations=10000, refine=True), "scored": cls(setting="scored", iterations=10000, refine=True)}
        if setting not in base:
            raise ValueError(f"pose setting must be one of {SETTINGS}, got {setting!r}")
        check_known_keys(cls, overrides, f"pose setting '{setting}' overrides")
        return replace(base[setting], **overrides)


@dataclass
class PoseResult:
    """Outcome of `estimate_pose`: `T` (4x4 T_cam_from_cloud) is None when `success` is False."""

    T: np.ndarray | None
    success: bool
    n_inliers: int
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # bool mask over the input
    message: str = ""


def _failure(n: int, message: str) -> PoseResult:
    return PoseResult(T=None, success=False, n_inliers=0, inliers=np.zeros(n, bool), message=message)


def _spread_rank(x: np.ndarray, rel_tol: float = 1e-6) -> int:
    """Number of directions in which the points spread (1 = collinear), from centred singular values."""
    s = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    return int(np.sum(s > rel_tol * max(s[0], 1e-12)))


def degeneracy(pixels: np.ndarray, points: np.ndarray, K: np.ndarray, min_correspondences: int = 4) -> str:
    """Why the input cannot give a pose ('' when it can)."""
    if pixels.ndim != 2 or pixels.shape[1] != 2 or points.ndim != 2 or points.shape[1] != 3:
        return f"expected Nx2 pixels and Nx3 points, got {pixels.shape} and {points.shape}"
    if len(pixels) != len(points):
        return f"{len(pixels)} pixels for {len(points)} points"
    if len(pixels) < min_correspondences:
        return f"too few correspondences ({len(pixels)} < {min_correspondences})"
    if not (np.isfinite(pixels).all() and np.isfinite(points).all()):
        return "non-finite correspondences"
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        return "invalid intrinsics"
    if np.max(np.ptp(points, axis=0)) == 0 or _spread_rank(points) < 2 or _spread_rank(pixels) < 2:
        return "degenerate (collinear or coincident) correspondences"
    return ""


def _inlier_mask(T: np.ndarray, pixels: np.ndarray, points: np.ndarray, K: np.ndarray, threshold: float) -> np.ndarray:
    uv, z = project(transform(T, points), K)
    err = np.linalg.norm(uv - pixels, axis=1)
    return (z > 0) & (err < threshold)


def _usac_params(config: PoseConfig, seed: int, prosac: bool = False) -> cv2.UsacParams:
    params = cv2.UsacParams()
    params.maxIterations = config.iterations
    params.threshold = config.reprojection_px
    params.confidence = config.confidence
    params.score = cv2.SCORE_METHOD_MAGSAC
    params.loMethod = cv2.LOCAL_OPTIM_SIGMA
    params.sampler = cv2.SAMPLING_PROSAC if prosac else cv2.SAMPLING_UNIFORM
    params.isParallel = False
    params.randomGeneratorState = seed & 0x7FFFFFFF
    return params


def estimate_pose(
    pixels: np.ndarray,
    points: np.ndarray,
    K: np.ndarray,
    setting: str = "reference",
    seed: int = 0,
    config: PoseConfig | None = None,
    scores: np.ndarray | None = None,
) -> PoseResult:
    """T_cam_from_cloud from 2D-3D correspondences (pixels Nx2 (u, v), cloud points Nx3) by PnP-RANSAC.

    `config` overrides the named `setting`; `scores` (N, higher = better) order the `scored` setting's
    sampling. The same seed gives the same pose. Never raises on bad correspondences: the failure and
    its reason are in the result.
    """
    config = config or PoseConfig.preset(setting)
    # writable contiguous copies: OpenCV rejects read-only arrays such as zero-copy Arrow views
    pixels, points, K = (np.array(a, np.float64) for a in (pixels, points, K))
    n = len(pixels) if pixels.ndim >= 1 else 0
    reason = degeneracy(pixels, points, K, config.min_correspondences)
    if reason:
        return _failure(n, reason)
    prosac = config.setting == "scored" and scores is not None and len(scores) == n
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable") if prosac else np.arange(n)
    pixels, points = pixels[order], points[order]
    cv2.setRNGSeed(int(seed) & 0x7FFFFFFF)
    try:
        if config.setting == "reference":
            ok, rvec, tvec, idx = cv2.solvePnPRansac(
                points, pixels, K, None,
                iterationsCount=config.iterations,
                reprojectionError=config.reprojection_px,
                confidence=config.confidence,
                flags=cv2.SOLVEPNP_P3P,
            )
        else:
            ok, _, rvec, tvec, idx = cv2.solvePnPRansac(points, pixels, K, None, params=_usac_params(config, int(seed), prosac))
        if not ok or idx is None or len(idx) < 4:
            return _failure(n, "RANSAC found no pose")
        inliers = np.zeros(n, bool)
        inliers[np.asarray(idx).reshape(-1)] = True
        if config.refine:
            rvec, tvec = cv2.solvePnPRefineLM(points[inliers], pixels[inliers], K, None, rvec, tvec)
    except cv2.error as exc:
        return _failure(n, f"OpenCV: {str(exc).strip().splitlines()[-1]}")
    T = make_pose(cv2.Rodrigues(rvec)[0], tvec)
    if not np.isfinite(T).all():
        return _failure(n, "non-finite pose")
    inliers = np.zeros(n, bool)
    inliers[order] = _inlier_mask(T, pixels, points, K, config.reprojection_px)
    return PoseResult(T=T, success=True, n_inliers=int(inliers.sum()), inliers=inliers, message="ok")
