"""Closed-form checks of the camera geometry."""

from __future__ import annotations

import numpy as np

from i2pbench import geometry as g

K = np.array([[500.0, 0, 319.5], [0, 510.0, 239.5], [0, 0, 1]])


def test_project_backproject_round_trip():
    depth = np.full((480, 640), 2.0, np.float32)
    depth[100:200, 300:400] = 1.25
    points, uv = g.backproject(depth, K)
    proj, z = g.project(points, K)
    assert np.allclose(proj, uv, atol=1e-4) and np.allclose(z, depth[uv[:, 1].astype(int), uv[:, 0].astype(int)])


def test_pixel_centre_convention():
    uv, _ = g.project(np.array([[0.0, 0.0, 1.0], [-319.5 / 500, -239.5 / 510, 1.0]]), K)
    col, row, inside = g.pixel_index(uv, 640, 480)
    assert (col.tolist(), row.tolist(), inside.all()) == ([320, 0], [240, 0], True)


def test_resize_intrinsics_keeps_pixel_centres():
    K2 = g.resize_intrinsics(K, 0.5, 0.25)
    X = np.array([[0.3, -0.2, 2.0]])
    uv, _ = g.project(X, K)
    uv2, _ = g.project(X, K2)
    assert np.allclose(uv2[0], [(uv[0, 0] + 0.5) * 0.5 - 0.5, (uv[0, 1] + 0.5) * 0.25 - 0.5])


def test_crop_pad_shifts_principal_point_exactly():
    image = np.arange(376 * 1241 * 3, dtype=np.uint32).reshape(376, 1241, 3).astype(np.uint8)
    out, K2, info = g.crop_pad(image, K, 640, 480)
    assert out.shape == (480, 640, 3)
    assert (info["offset_x"], info["offset_y"]) == (300, -52)
    assert K2[0, 2] == K[0, 2] - 300 and K2[1, 2] == K[1, 2] + 52
    assert np.array_equal(out[52:52 + 376], image[:, 300:940]) and not out[:52].any() and not out[428:].any()


def test_perturb_pose_has_exact_magnitudes():
    T = g.make_pose(np.eye(3), [1.0, 2.0, 3.0])
    P = g.perturb_pose(T, 7.5, 0.2, np.random.default_rng(3))
    delta = P @ g.invert(T)
    assert abs(g.rotation_angle_deg(delta[:3, :3]) - 7.5) < 1e-9
    assert abs(np.linalg.norm(delta[:3, 3]) - 0.2) < 1e-12
    assert g.seed_for("a/b/c/1", 0) == g.seed_for("a/b/c/1", 0) != g.seed_for("a/b/c/2", 0)


def test_visibility_hides_points_behind_a_wall():
    wall = np.stack(np.meshgrid(np.linspace(-1, 1, 200), np.linspace(-1, 1, 200)), -1).reshape(-1, 2)
    front = np.c_[wall, np.full(len(wall), 2.0)]
    behind = np.array([[0.0, 0.0, 4.0], [5.0, 0.0, 4.0]])  # second one is outside the wall's shadow but outside the image too
    beside = np.array([[2.2, 0.0, 4.0]])  # visible past the wall's edge
    visible = g.visible_points(np.r_[front, behind, beside], K, 640, 480, splat_radius=2)
    _, _, inside = g.pixel_index(g.project(front, K)[0], 640, 480)
    assert 0.9 < inside.mean() < 1 and np.array_equal(visible[: len(front)], inside)
    assert not visible[len(front)] and not visible[len(front) + 1] and visible[-1]


def test_overlap_uses_image_depth_when_given():
    points = np.array([[0.0, 0.0, 2.0], [0.1, 0.0, 3.0]])
    depth = np.full((480, 640), 2.0, np.float32)
    assert g.overlap_ratio(points, np.eye(4), K, 640, 480) == 1.0
    assert g.overlap_ratio(points, np.eye(4), K, 640, 480, depth) == 0.5


def test_nearest_point_per_pixel_returns_the_front_point_and_splats():
    # Two points on the optical axis (the nearer one is index 1), one far to the side.
    points = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0], [1.0, 0.0, 2.0]])
    depth, index = g.nearest_point_per_pixel(points, K, 640, 480)
    assert index[240, 320] == 1 and depth[240, 320] == np.float32(2.0)
    assert index[240, 570] == 2 and (index >= 0).sum() == 2
    depth, index = g.nearest_point_per_pixel(points, K, 640, 480, splat_radius=2)
    assert (index == 1).sum() == 25 and (index[238:243, 318:323] == 1).all() and np.isinf(depth[240, 317])
