"""Checks that a sample's GT pose is right, shared by the converter tests: cloud points projected by the
GT land on pixels of their own colour (and depth), and a small pose error breaks that."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from i2pbench import geometry
from i2pbench.geometry import perturb_pose, pixel_index, project, transform, visible_points


def gt_agreement(sample, T=None) -> tuple[float, float]:
    """Median colour difference (0-255, mean over channels) and median |depth| difference (m) between
    the visible cloud points projected by T (default: the GT) and the pixels they land on."""
    T = sample.T_cam_from_cloud if T is None else T
    cam = transform(T, sample.points.astype(np.float64))
    depth_m = sample.depth_m
    vis = visible_points(cam, sample.intrinsics, sample.width, sample.height, depth_m)
    uv, z = project(cam[vis], sample.intrinsics)
    col, row, _ = pixel_index(uv, sample.width, sample.height)
    colour_err = np.abs(sample.image[row, col].astype(int) - sample.colors[vis].astype(int)).mean(axis=1)
    d = depth_m[row, col]
    return float(np.median(colour_err)), float(np.median(np.abs(d[d > 0] - z[d > 0])))


def assert_gt_right(sample, colour_tol: float = 12.0, depth_tol: float = 0.02) -> None:
    colour, depth = gt_agreement(sample)
    assert colour < colour_tol and depth < depth_tol, (sample.sample_id, colour, depth)
    # The check can fail: 3 degrees and 5 cm off, colours and depths disagree.
    wrong = perturb_pose(sample.T_cam_from_cloud, 3.0, 0.05, np.random.default_rng(0))
    colour_w, depth_w = gt_agreement(sample, wrong)
    assert colour_w > 2 * colour and depth_w > 2 * depth, (sample.sample_id, colour_w, depth_w)


def check_projection(sample, max_colour_diff: int = 40, min_share: float = 0.9) -> float:
    """Share of coloured cloud points that project by the GT pose onto a pixel of (nearly) their colour;
    asserts it is at least `min_share` and that a 3-degree pose error at least doubles the mean colour error."""

    def compare(T):
        cam = geometry.transform(T, sample.points.astype(np.float64))
        uv, z = geometry.project(cam, sample.intrinsics)
        col, row, inside = geometry.pixel_index(uv, sample.width, sample.height)
        pixel = np.zeros((len(uv), 3), int)
        pixel[inside] = sample.image[row[inside], col[inside]]
        keep = inside & (sample.colors.astype(int).sum(1) > 0) & (pixel.sum(1) > 0)  # 0 = uncoloured / padding
        diff = np.abs(pixel[keep] - sample.colors[keep].astype(int)).max(1)
        return float(np.mean(diff <= max_colour_diff)), float(diff.mean()), int(keep.sum())

    good, error, n = compare(sample.T_cam_from_cloud)
    assert n > 500, f"{sample.sample_id}: only {n} points to check"
    assert good >= min_share, f"{sample.sample_id}: {good:.3f} of points match their pixel colour"
    wrong = geometry.make_pose(Rotation.from_euler("y", 3, degrees=True).as_matrix(), [0, 0, 0]) @ sample.T_cam_from_cloud
    assert compare(wrong)[1] > 2 * error
    return good


