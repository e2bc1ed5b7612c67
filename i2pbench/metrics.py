"""Registration metrics as defined by 2D3D-MATR (REFERENCE.md section 2), per sample.

All distances are returned in metres. A sample whose cloud was rescaled at conversion time (KITTI with
`--max-depth-scale`) stores `cloud_scale` in `sample.source` (stored cloud units = metres * cloud_scale,
translations of its poses likewise); `metric_scale` turns stored units back into metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .geometry import lookup_depth, pixel_index, project, transform
from .sample import Sample


def metric_scale(sample: Sample) -> float:
    """Metres per stored cloud unit: 1 / `source["cloud_scale"]` (1 when the cloud was not rescaled)."""
    scale = float(sample.source.get("cloud_scale", 1.0))
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"{sample.sample_id}: source.cloud_scale must be a positive number, got {scale}")
    return 1.0 / scale


def rotation_error_deg(T_gt: np.ndarray, T_est: np.ndarray) -> float:
    """RRE: geodesic angle between the rotations, arccos((trace(R_est^T R_gt) - 1) / 2), in degrees.

    Both rotations are first projected onto SO(3) (scipy's nearest rotation): real GT poses are not
    exactly orthonormal (7-Scenes rotations are scaled by ~0.99993), and in the trace formula that
    scale alone reads as a 0.8 degree error of a perfect estimate."""
    gt, est = Rotation.from_matrix(T_gt[:3, :3]), Rotation.from_matrix(T_est[:3, :3])
    return float(np.degrees((est.inv() * gt).magnitude()))


def euler_sum_error_deg(T_gt: np.ndarray, T_est: np.ndarray) -> float:
    """RRE as DeepI2P and CorrI2P score it: the sum of the absolute Euler angles ('xzy', extrinsic, in
    degrees) of the relative rotation R_est^T R_gt (the rotation of T_est^-1 T_gt); both rotations are
    projected onto SO(3) first, as for `rotation_error_deg`."""
    gt, est = Rotation.from_matrix(T_gt[:3, :3]), Rotation.from_matrix(T_est[:3, :3])
    return float(np.abs((est.inv() * gt).as_euler("xzy", degrees=True)).sum())


def translation_error(T_gt: np.ndarray, T_est: np.ndarray, scale: float = 1.0) -> float:
    """RTE as 2D3D-MATR writes it: ||t_gt - t_est|| in metres (`scale` = metres per stored unit). It
    depends on the cloud's frame: t is where the cloud's origin lies in the camera, so a rotation error
    moves it by the origin's distance from the camera times the angle (`camera_centre_error` does not)."""
    return float(np.linalg.norm(T_gt[:3, 3] - T_est[:3, 3]) * scale)


def camera_centre_error(T_gt: np.ndarray, T_est: np.ndarray, scale: float = 1.0) -> float:
    """RTE between the camera centres in the cloud's frame, ||R_gt^T t_gt - R_est^T t_est|| in metres: the
    same for any rigid choice of the cloud's frame, and equal to `translation_error` when the rotations
    agree (both rotations projected onto SO(3) first, as for `rotation_error_deg`)."""
    def centre(T: np.ndarray) -> np.ndarray:
        return -Rotation.from_matrix(T[:3, :3]).as_matrix().T @ np.asarray(T[:3, 3], np.float64)

    return float(np.linalg.norm(centre(T_gt) - centre(T_est)) * scale)


def registration_rmse(points: np.ndarray, T_gt: np.ndarray, T_est: np.ndarray, scale: float = 1.0) -> float:
    """RMSE: sqrt(mean over ALL cloud points of ||T_gt p - T_est p||^2), in metres.

    Computed from the cloud's moments: with D = R_gt - R_est and d = t_gt - t_est,
    sum ||D p + d||^2 = trace(D^T D sum p p^T) + 2 d^T D sum p + N |d|^2 (one 3x3 product over the points
    instead of moving them twice; equal to the direct sum to float64 rounding)."""
    p = np.asarray(points, np.float64)
    if len(p) == 0:
        return float("nan")
    D = np.asarray(T_gt, np.float64)[:3, :3] - np.asarray(T_est, np.float64)[:3, :3]
    d = np.asarray(T_gt, np.float64)[:3, 3] - np.asarray(T_est, np.float64)[:3, 3]
    second, first = p.T @ p, p.sum(axis=0)
    total = np.trace(D.T @ D @ second) + 2 * d @ D @ first + len(p) * d @ d
    return float(np.sqrt(max(total, 0.0) / len(p)) * scale)


def unproject(pixels: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (N,3 float64) at depth z along the rays of sub-pixel (u, v) coordinates."""
    rays = np.column_stack([pixels[:, 0], pixels[:, 1], np.ones(len(pixels))]) @ np.linalg.inv(K).T
    return rays * np.asarray(z, np.float64)[:, None]


def inlier_mask_3d(
    pixels: np.ndarray,
    points: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    T_gt: np.ndarray,
    radius_m: float,
    scale: float = 1.0,
    depth_limit_m: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Per correspondence: (lifted, inlier). The pixel is lifted to 3D with the image's own depth at its
    nearest pixel; the cloud point is moved into the camera by the GT pose; inlier when the two lie closer
    than `radius_m`. A pixel outside the image, without depth, or with depth beyond `depth_limit_m` is not
    lifted (lifted False) and is never an inlier."""
    pixels = np.asarray(pixels, np.float64).reshape(-1, 2)
    z = lookup_depth(depth_m, pixels)
    lifted = (z > 0) & np.isfinite(z) & (z <= depth_limit_m)
    inlier = np.zeros(len(pixels), bool)
    if lifted.any():
        lifted_points = unproject(pixels[lifted], z[lifted], K)
        moved = transform(T_gt, np.asarray(points, np.float64).reshape(-1, 3)[lifted]) * scale
        inlier[lifted] = np.linalg.norm(lifted_points - moved, axis=1) < radius_m
    return lifted, inlier


def reprojection_errors(pixels: np.ndarray, points: np.ndarray, K: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Pixel distance between each predicted pixel and its cloud point projected by the GT pose
    (inf for points behind the camera)."""
    cam = transform(T_gt, np.asarray(points, np.float64).reshape(-1, 3))
    uv, _ = project(cam, K)
    err = np.linalg.norm(uv - np.asarray(pixels, np.float64).reshape(-1, 2), axis=1)
    return np.where(np.isfinite(err), err, np.inf)


def inlier_ratio_3d(pixels, points, depth_m, K, T_gt, radius_m: float, scale: float = 1.0, depth_limit_m: float = 6.0) -> float:
    """IR as 2D3D-MATR computes it: inliers (`inlier_mask_3d`) over ALL correspondences, so a pixel outside
    the image, without depth or beyond `depth_limit_m` counts as an outlier (NaN without correspondences)."""
    if len(pixels) == 0:
        return float("nan")
    _, inlier = inlier_mask_3d(pixels, points, depth_m, K, T_gt, radius_m, scale, depth_limit_m)
    return float(inlier.mean())


def inlier_ratio_depth_only(pixels, points, depth_m, K, T_gt, radius_m: float, scale: float = 1.0) -> tuple[float, float]:
    """(IR_depth, no-depth share): the inlier ratio over only the correspondences whose pixel lies in the
    image with depth (NaN when none has), and the share left out (NaN without correspondences). Not
    MATR's definition: leaving correspondences out lets a method raise it by putting pixels off the image."""
    if len(pixels) == 0:
        return float("nan"), float("nan")
    lifted, inlier = inlier_mask_3d(pixels, points, depth_m, K, T_gt, radius_m, scale)
    n_lifted = int(lifted.sum())
    ir = float(inlier.sum() / n_lifted) if n_lifted else float("nan")
    return ir, 1.0 - n_lifted / len(pixels)


def inlier_ratio_px(pixels, points, K, T_gt, radius_px: float, width: int, height: int) -> float:
    """IR_px: share of ALL correspondences whose pixel lies in the image and whose GT reprojection error is
    below `radius_px` (NaN without correspondences)."""
    if len(pixels) == 0:
        return float("nan")
    _, _, inside = pixel_index(np.asarray(pixels, np.float64).reshape(-1, 2), width, height)
    return float(np.mean(inside & (reprojection_errors(pixels, points, K, T_gt) < radius_px)))


def edge_precision(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Edge precision: the share of the `predicted` (seg2d id i, seg3d id j) pairs that are among the GT
    edges `truth` with IoU > 0 (structured EDGE_DTYPE arrays); NaN without a predicted edge."""
    if len(predicted) == 0:
        return float("nan")
    true = {(int(i), int(j)) for i, j, iou in zip(truth["i"], truth["j"], truth["iou"]) if iou > 0}
    return float(np.mean([(int(i), int(j)) in true for i, j in zip(predicted["i"], predicted["j"])]))
