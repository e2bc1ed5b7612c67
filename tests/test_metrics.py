"""Closed-form checks of the per-sample registration metrics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from i2pbench.geometry import backproject, invert, make_pose, perturb_pose, project, transform
from i2pbench.metrics import (
    camera_centre_error,
    inlier_ratio_3d,
    inlier_ratio_depth_only,
    inlier_ratio_px,
    metric_scale,
    registration_rmse,
    reprojection_errors,
    rotation_error_deg,
    translation_error,
)
from i2pbench.toy import toy_sample


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return make_pose(Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(), rng.uniform(-2, 2, 3))


def gt_correspondences(sample, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n exact correspondences: depth pixels (at pixel centres) and their cloud-frame 3D points."""
    cam, uv = backproject(sample.depth_m, sample.intrinsics)
    pick = rng.choice(len(cam), n, replace=False)
    return uv[pick].astype(np.float64), transform(invert(sample.T_cam_from_cloud), cam[pick].astype(np.float64))


def test_translation_offset_gives_rmse_equal_to_offset():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 3)) * 3
    T = random_pose(rng)
    offset = make_pose(np.eye(3), [0.03, -0.04, 0.0])  # |d| = 0.05
    assert registration_rmse(points, T, offset @ T) == pytest.approx(0.05, abs=1e-12)
    assert translation_error(T, offset @ T) == pytest.approx(0.05, abs=1e-12)
    assert rotation_error_deg(T, offset @ T) == pytest.approx(0.0, abs=1e-6)


def test_camera_centre_rte_ignores_the_cloud_frame_and_matr_rte_does_not():
    # A camera 4 m from the cloud's origin (along its z axis) is rotated by 1 degree about its own centre:
    # its centre stays put, so the camera-centre RTE is 0, while the origin swings by the chord
    # 2 * 4 m * sin(0.5 deg) = 6.98 cm in the camera, which MATR's ||t_gt - t_est|| reports.
    T_gt = make_pose(np.eye(3), [0.0, 0.0, 4.0])
    turn = make_pose(Rotation.from_rotvec(np.radians([0.0, 1.0, 0.0])).as_matrix(), np.zeros(3))
    T_est = turn @ T_gt
    assert camera_centre_error(T_gt, T_est) == pytest.approx(0.0, abs=1e-12)
    assert translation_error(T_gt, T_est) == pytest.approx(2 * 4.0 * np.sin(np.radians(0.5)), rel=1e-9)
    # moving the estimated centre by 3 cm sideways gives 3 cm whatever the rotation error, in every frame
    shifted = T_est @ make_pose(np.eye(3), [0.03, 0.0, 0.0])  # the centre moves to (-0.03, 0, -4) in the cloud
    assert camera_centre_error(T_gt, shifted) == pytest.approx(0.03, abs=1e-12)
    rng = np.random.default_rng(4)
    for _ in range(5):
        G = random_pose(rng)  # another frame for the cloud: poses become T @ inv(G)
        assert camera_centre_error(T_gt @ invert(G), shifted @ invert(G)) == pytest.approx(0.03, abs=1e-9)
        assert translation_error(T_gt @ invert(G), shifted @ invert(G)) != pytest.approx(translation_error(T_gt, shifted), abs=1e-3)
    # equal rotations: both definitions give the same value
    assert camera_centre_error(T_gt, make_pose(np.eye(3), [0.0, 0.05, 4.0])) == pytest.approx(translation_error(T_gt, make_pose(np.eye(3), [0.0, 0.05, 4.0])))


def test_rotation_rmse_on_a_circle_is_the_chord():
    # points on the unit circle about the z axis, rotated by theta: every point moves by 2 sin(theta / 2)
    angles = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    points = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    theta = np.radians(30)
    R = Rotation.from_rotvec([0, 0, theta]).as_matrix()
    assert registration_rmse(points, np.eye(4), make_pose(R, np.zeros(3))) == pytest.approx(2 * np.sin(theta / 2), rel=1e-12)


def test_ninety_degree_rotation_gives_rre_90():
    rng = np.random.default_rng(1)
    T = random_pose(rng)
    R90 = Rotation.from_rotvec(np.radians(90) * np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])).as_matrix()
    assert rotation_error_deg(T, make_pose(R90, np.zeros(3)) @ T) == pytest.approx(90.0, abs=1e-9)
    assert rotation_error_deg(T, make_pose(R90, np.zeros(3)) @ T) == pytest.approx(rotation_error_deg(make_pose(R90, np.zeros(3)) @ T, T))


def test_rre_ignores_the_scale_of_a_not_quite_orthonormal_gt_rotation():
    rng = np.random.default_rng(8)
    T = random_pose(rng)
    scaled = T.copy()
    scaled[:3, :3] *= 0.99993  # as the 7-Scenes GT poses are
    naive = np.degrees(np.arccos(np.clip((np.trace(T[:3, :3].T @ scaled[:3, :3]) - 1) / 2, -1, 1)))
    assert naive > 0.7  # the raw trace formula would report a perfect estimate as 0.8 degrees off
    assert rotation_error_deg(scaled, T) < 1e-6
    R5 = make_pose(Rotation.from_rotvec([0, np.radians(5), 0]).as_matrix(), np.zeros(3))
    assert rotation_error_deg(scaled, R5 @ T) == pytest.approx(5.0, abs=1e-6)


def test_metric_scale_undoes_the_stored_cloud_scale():
    rng = np.random.default_rng(2)
    s = 0.25  # stored = metres * s
    sample = toy_sample(0, width=80, height=60)
    sample.source["cloud_scale"] = s
    assert metric_scale(sample) == 4.0
    T = random_pose(rng)
    points_stored = rng.normal(size=(100, 3)) * s
    shifted = make_pose(np.eye(3), [0.1 * s, 0.0, 0.0]) @ T  # 10 cm in metres
    assert registration_rmse(points_stored, T, shifted, metric_scale(sample)) == pytest.approx(0.1)
    assert translation_error(T, shifted, metric_scale(sample)) == pytest.approx(0.1)
    sample.source["cloud_scale"] = 0
    with pytest.raises(ValueError, match="cloud_scale"):
        metric_scale(sample)


def test_perturbed_pose_has_exactly_the_asked_angle_and_translation():
    rng = np.random.default_rng(3)
    T = random_pose(rng)
    for angle, trans in [(5.0, 0.1), (30.0, 0.0), (0.0, 0.25), (120.0, 1.5)]:
        P = perturb_pose(T, angle, trans, rng)
        assert rotation_error_deg(T, P) == pytest.approx(angle, abs=1e-6)
        delta = P @ invert(T)  # the camera-side motion applied
        assert np.linalg.norm(delta[:3, 3]) == pytest.approx(trans, abs=1e-9)
        if angle == 0.0:
            assert translation_error(T, P) == pytest.approx(trans, abs=1e-9)


def test_inlier_ratio_3d_of_a_known_inlier_share():
    rng = np.random.default_rng(4)
    sample = toy_sample(1, width=160, height=120)
    pixels, points = gt_correspondences(sample, 200, rng)
    outliers = rng.choice(200, 70, replace=False)
    direction = rng.normal(size=(70, 3))
    points[outliers] += 0.2 * direction / np.linalg.norm(direction, axis=1, keepdims=True)  # 20 cm > 5 cm
    assert inlier_ratio_3d(pixels, points, sample.depth_m, sample.intrinsics, sample.T_cam_from_cloud, 0.05) == pytest.approx(130 / 200)
    # a 30 cm radius accepts the 20 cm outliers too
    assert inlier_ratio_3d(pixels, points, sample.depth_m, sample.intrinsics, sample.T_cam_from_cloud, 0.3) == 1.0


def test_pixels_without_depth_are_outliers_of_ir_and_left_out_of_ir_depth():
    rng = np.random.default_rng(5)
    sample = toy_sample(2, width=160, height=120)
    pixels, points = gt_correspondences(sample, 100, rng)
    points[:20] += np.array([0.0, 0.0, 0.5])  # 20 outliers
    holes = np.arange(80, 100)  # 20 inliers whose depth pixel is erased
    depth_m = sample.depth_m.copy()
    depth_m[pixels[holes, 1].astype(int), pixels[holes, 0].astype(int)] = 0
    assert inlier_ratio_3d(pixels, points, depth_m, sample.intrinsics, sample.T_cam_from_cloud, 0.05) == pytest.approx(60 / 100)
    ir_depth, no_depth = inlier_ratio_depth_only(pixels, points, depth_m, sample.intrinsics, sample.T_cam_from_cloud, 0.05)
    assert no_depth == pytest.approx(0.2) and ir_depth == pytest.approx(60 / 80)
    assert np.isnan(inlier_ratio_3d(pixels[:0], points[:0], depth_m, sample.intrinsics, sample.T_cam_from_cloud, 0.05))


def test_matr_ir_on_a_hand_computed_case_with_holes_far_depth_and_off_image_pixels():
    """A 4x4 image, K = f 2, c (1.5, 1.5), GT identity. Depth: 1 m everywhere but a hole at (0, 0) and 7 m at
    (3, 3). Six correspondences: two exact (pixel (1, 1) and (2, 2) lifted to their depth), one exact at the
    hole, one exact at 7 m (beyond MATR's 6 m limit), one 10 cm off, one pixel outside the image pointing
    at a correct point. MATR counts all six: 2 inliers / 6. The depth-only ratio keeps the 7 m one (3 of
    the 4 with depth are within 5 cm) and leaves out the hole and the off-image pixel."""
    K = np.array([[2.0, 0, 1.5], [0, 2.0, 1.5], [0, 0, 1]])
    depth = np.ones((4, 4), np.float32)
    depth[0, 0], depth[3, 3] = 0.0, 7.0

    def lift(u, v, z):
        return [(u - 1.5) / 2 * z, (v - 1.5) / 2 * z, z]

    pixels = np.array([[1, 1], [2, 2], [0, 0], [3, 3], [1, 2], [-5, 1]], np.float64)
    points = np.array([lift(1, 1, 1), lift(2, 2, 1), lift(0, 0, 1), lift(3, 3, 7), lift(1, 2, 1.1), lift(1, 1, 1)])
    assert inlier_ratio_3d(pixels, points, depth, K, np.eye(4), 0.05, depth_limit_m=6.0) == pytest.approx(2 / 6)
    ir_depth, no_depth = inlier_ratio_depth_only(pixels, points, depth, K, np.eye(4), 0.05)
    assert ir_depth == pytest.approx(3 / 4) and no_depth == pytest.approx(2 / 6)


def test_off_image_pixels_lower_ir_and_ir_px():
    """The inflation the depth-only ratio allowed: half the correspondences wrong with pixels off the image."""
    rng = np.random.default_rng(8)
    sample = toy_sample(4, width=160, height=120)
    pixels, points = gt_correspondences(sample, 100, rng)
    pixels[50:] = -50.0  # the wrong half: off the image
    points[50:] = points[:50] + 1.0
    K, T = sample.intrinsics, sample.T_cam_from_cloud
    assert inlier_ratio_3d(pixels, points, sample.depth_m, K, T, 0.05) == pytest.approx(0.5)
    assert inlier_ratio_px(pixels, points, K, T, 8.0, 160, 120) == pytest.approx(0.5)
    assert inlier_ratio_depth_only(pixels, points, sample.depth_m, K, T, 0.05)[0] == 1.0  # what a cheat would show


def test_inlier_ratio_3d_in_a_rescaled_cloud():
    rng = np.random.default_rng(6)
    sample = toy_sample(3, width=160, height=120)
    pixels, points = gt_correspondences(sample, 50, rng)
    s = 0.2
    T_scaled = sample.T_cam_from_cloud.copy()
    T_scaled[:3, 3] *= s
    points_scaled = points * s
    points_scaled[:10] += 0.04 * s * np.array([1.0, 0, 0])  # 4 cm in metres: still inliers at 5 cm
    points_scaled[10:15] += 0.06 * s * np.array([0, 1.0, 0])  # 6 cm: outliers
    assert inlier_ratio_3d(pixels, points_scaled, sample.depth_m, sample.intrinsics, T_scaled, 0.05, scale=1 / s) == pytest.approx(45 / 50)


def test_inlier_ratio_px_of_a_known_inlier_share_and_the_radius_edge():
    rng = np.random.default_rng(7)
    K = np.array([[500.0, 0, 500], [0, 500.0, 500], [0, 0, 1]])  # a 1000 x 1000 image holds every projection
    T = random_pose(rng)
    cam = np.column_stack([rng.uniform(-1, 1, 100), rng.uniform(-1, 1, 100), rng.uniform(2, 6, 100)])
    points = transform(invert(T), cam)
    pixels, _ = project(cam, K)
    shift = np.zeros((100, 2))
    shift[:30, 0] = 7.9  # inside 8 px
    shift[30:60, 1] = -8.1  # outside
    angle = rng.uniform(0, 2 * np.pi, 10)
    shift[60:70] = 25 * np.column_stack([np.cos(angle), np.sin(angle)])  # far outliers
    assert reprojection_errors(pixels + shift, points, K, T)[:30] == pytest.approx(np.full(30, 7.9))
    assert inlier_ratio_px(pixels + shift, points, K, T, 8.0, 1000, 1000) == pytest.approx(60 / 100)  # 30 shifted 7.9 + 30 exact
    behind = points.copy()
    behind[70:] = transform(invert(T), cam[70:] * np.array([1, 1, -1]))  # behind the camera: never inliers
    assert inlier_ratio_px(pixels + shift, behind, K, T, 8.0, 1000, 1000) == pytest.approx(30 / 100)


def test_rmse_from_moments_equals_the_direct_sum_far_from_the_origin():
    """The closed form must not lose precision when the cloud lies 1 km from its frame's origin (a KITTI
    world frame) and the error is a small rotation about the cloud itself."""
    rng = np.random.default_rng(9)
    points = rng.normal(0, 5.0, (5000, 3)) + np.array([1000.0, -400.0, 20.0])
    T = random_pose(rng)
    R = Rotation.from_rotvec([0.0, 0.002, 0.001]).as_matrix()
    centre = points.mean(axis=0)
    about_cloud = make_pose(R, centre - R @ centre)  # rotate about the cloud's centre
    T_est = T @ about_cloud
    direct = np.sqrt(np.mean(np.sum((transform(T, points) - transform(T_est, points)) ** 2, axis=1)))
    assert registration_rmse(points, T, T_est) == pytest.approx(direct, rel=1e-6)
