"""HC-pruning (Sec. 4.4 and Appendix B; no learning): correspondences kept by graph-aware projection
consistency.

1. Region pose T~: PnP-RANSAC (`pnp_solver`: OpenCV's USAC, or P3P as the demo; `pnp_iterations`,
   `pnp_reprojection_px`, seeded) on the centres of the edge-linked region pairs, linked = raw E^ >=
   `edge_threshold` (the predicted edges). No T~ is formed when there are fewer than 4 links, RANSAC
   fails, or T~ is farther from the prior than `fallback_rotation_deg` / `fallback_translation_m` (the
   demo's rule); criterion II then projects with the prior.
2. Criterion I: the pixel's 2D region and the point's 3D region are linked AND the reprojection error
   under T~ is at most `delta_rej`. Without T~ the reprojection test is dropped (it would test against
   the prior, as far off as the prior's noise, 10 deg in ablation-office, while delta_rej is meant for a
   pose fitted to the links), so criterion I keeps the linked correspondences; with no link at all it
   takes no part in the union (keeping nothing would leave the runner no pose).
3. Criterion II: s = (p - p_1, ..., p - p_M) and t = (pi(P|T~) - q_1, ..., pi(P|T~) - q_M) with
   q = E^ pi(centres_3d | T~) (the E^-weighted projected 3D centres of each 2D region; regions whose
   row of E^ is empty and 3D centres behind the camera take no part); the score is cos(s, t) and
   `tau_rej` keeps the top `tau_rej_keep` share ("top-k", the paper's 85 %) or those at least
   `tau_rej_fixed` ("fixed").
4. The union of the enabled criteria is kept (`criterion_1` / `criterion_2`; neither = keep all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from i2pbench.geometry import invert, project, rotation_angle_deg, transform
from i2pbench.pose import PoseConfig, estimate_pose

from .config import HgI2PConfig


@dataclass
class Pruned:
    """The kept mask, each criterion's verdict, the pose T~ and whether it is the prior (fallback: no
    T~ could be formed)."""

    keep: np.ndarray
    criterion_1: np.ndarray
    criterion_2: np.ndarray
    pose: np.ndarray
    fallback: bool


def region_pose(links: np.ndarray, centres_2d: np.ndarray, centres_3d: np.ndarray, K: np.ndarray, prior: np.ndarray, config: HgI2PConfig, seed: int) -> tuple[np.ndarray, bool]:
    """(T~, fell back to the prior) from PnP-RANSAC on the linked region centres (module docstring)."""
    rows, cols = np.nonzero(links)
    if len(rows) < 4:
        return prior, True
    solver = "reference" if config.pnp_solver == "p3p" else "fast"
    setting = PoseConfig(setting=solver, iterations=config.pnp_iterations, reprojection_px=config.pnp_reprojection_px)
    found = estimate_pose(centres_2d[rows], centres_3d[cols], K, config=setting, seed=seed)
    if not found.success:
        return prior, True
    delta = found.T @ invert(prior)
    if rotation_angle_deg(delta[:3, :3]) > config.fallback_rotation_deg or np.linalg.norm(delta[:3, 3]) > config.fallback_translation_m:
        return prior, True
    return found.T, False


def consistency_scores(pixels: np.ndarray, projected: np.ndarray, edges: np.ndarray, centres_2d: np.ndarray, centres_uv: np.ndarray, centres_in_front: np.ndarray) -> np.ndarray:
    """cos(s, t) of criterion II per correspondence (-1 where it cannot be formed)."""
    weights = edges * centres_in_front[None]
    rows = weights.sum(1) > 0
    scores = np.full(len(pixels), -1.0)
    finite = np.isfinite(projected).all(1)
    if not rows.any() or not finite.any():
        return scores
    q = (weights[rows] / weights[rows].sum(1, keepdims=True)) @ np.where(centres_in_front[:, None], centres_uv, 0.0)  # (M', 2)
    s = pixels[finite, None, :] - centres_2d[None, rows]  # (C', M', 2)
    t = projected[finite, None, :] - q[None]
    dot = (s * t).sum((1, 2))
    norm = np.sqrt((s * s).sum((1, 2)) * (t * t).sum((1, 2)))
    scores[finite] = np.where(norm > 0, dot / np.maximum(norm, 1e-12), -1.0)
    return scores


def prune(
    pixels: np.ndarray,
    points: np.ndarray,
    pixel_regions: np.ndarray,
    point_regions: np.ndarray,
    edges: np.ndarray,
    centres_2d: np.ndarray,
    centres_3d: np.ndarray,
    K: np.ndarray,
    prior: np.ndarray,
    config: HgI2PConfig,
    seed: int,
) -> Pruned:
    """HC-pruning of C correspondences (stored pixels (C, 2), points (C, 3) in the frame `prior` maps,
    their compact 2D / 3D regions (-1 = none)) with the raw E^ (M, N) (module docstring)."""
    n = len(pixels)
    links = (edges >= config.edge_threshold) & (edges > 0)
    pose, fallback = region_pose(links, centres_2d, centres_3d, K, prior, config, seed)
    projected, _ = project(transform(pose, points.astype(np.float64)), K)
    with np.errstate(invalid="ignore"):
        error = np.linalg.norm(pixels - projected, axis=1)
    inside = (pixel_regions >= 0) & (point_regions >= 0)
    linked = np.zeros(n, bool)
    linked[inside] = links[pixel_regions[inside], point_regions[inside]]
    first = linked if fallback else linked & (error <= config.delta_rej)
    centres_uv, z = project(transform(pose, centres_3d), K)
    scores = consistency_scores(pixels.astype(np.float64), projected, edges, centres_2d.astype(np.float64), centres_uv, z > 0)
    if config.tau_rej == "top-k":
        second = np.zeros(n, bool)
        second[np.argsort(-scores, kind="stable")[: math.ceil(config.tau_rej_keep * n)]] = True
    else:
        second = scores >= config.tau_rej_fixed
    used = [c for c, on in ((first, config.criterion_1 and links.any()), (second, config.criterion_2)) if on]
    keep = np.logical_or.reduce(used) if used else np.ones(n, bool)
    return Pruned(keep, first, second, pose, fallback)
