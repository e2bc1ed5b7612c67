"""estimate_pose: recovers known poses through noise and outliers, is seeded, fails softly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from i2pbench.geometry import invert, make_pose, project, transform
from i2pbench.metrics import rotation_error_deg, translation_error
from i2pbench.pose import PoseConfig, estimate_pose

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def scene(n: int = 1000, outlier_share: float = 0.4, noise_px: float = 1.0, seed: int = 0):
    """Correspondences of a known pose: noisy projections, a share replaced by random pixels."""
    rng = np.random.default_rng(seed)
    T = make_pose(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), [0.4, -0.2, 1.0])
    cam = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(2, 6, n)])
    points = transform(invert(T), cam)
    pixels, _ = project(cam, K)
    pixels += rng.normal(0, noise_px, pixels.shape)
    outliers = rng.random(n) < outlier_share
    pixels[outliers] = rng.uniform([0, 0], [640, 480], (outliers.sum(), 2))
    return pixels, points, T, outliers


@pytest.mark.parametrize("setting", ["reference", "fast", "scored"])
def test_recovers_a_known_pose_through_noise_and_outliers(setting):
    pixels, points, T, outliers = scene()
    result = estimate_pose(pixels, points, K, setting=setting, seed=3)
    assert result.success, result.message
    assert rotation_error_deg(T, result.T) < 0.3
    assert translation_error(T, result.T) < 0.02
    # the inlier mask finds the true inliers (a few random outliers fall within 8 px by chance)
    assert result.inliers[~outliers].mean() > 0.99
    assert result.inliers[outliers].mean() < 0.05
    assert result.n_inliers == int(result.inliers.sum())


@pytest.mark.parametrize("setting", ["reference", "fast", "scored"])
def test_same_seed_gives_identical_poses(setting):
    pixels, points, _, _ = scene(outlier_share=0.7, seed=1)
    first = estimate_pose(pixels, points, K, setting=setting, seed=11)
    second = estimate_pose(pixels, points, K, setting=setting, seed=11)
    assert first.success and second.success
    assert np.array_equal(first.T, second.T)
    assert np.array_equal(first.inliers, second.inliers)


def test_read_only_inputs_are_accepted():
    pixels, points, T, _ = scene(n=200, outlier_share=0.2)
    K_ro = K.copy()
    for array in (pixels, points, K_ro):
        array.flags.writeable = False
    result = estimate_pose(pixels, points, K_ro, seed=0)
    assert result.success and translation_error(T, result.T) < 0.02


def test_refinement_does_not_hurt_the_reference_setting():
    pixels, points, T, _ = scene(noise_px=2.0, seed=2)
    plain = estimate_pose(pixels, points, K, seed=0)
    refined = estimate_pose(pixels, points, K, seed=0, config=PoseConfig.preset("reference", refine=True))
    assert refined.success and plain.success
    assert translation_error(T, refined.T) <= translation_error(T, plain.T) + 1e-3


@pytest.mark.parametrize(
    "case, reason",
    [
        ("three", "too few"),
        ("nan", "non-finite"),
        ("collinear", "collinear"),
        ("coincident", "collinear"),
        ("mismatch", "pixels for"),
        ("bad_K", "intrinsics"),
    ],
)
def test_degenerate_input_fails_without_raising(case, reason):
    pixels, points, _, _ = scene(n=50, outlier_share=0.0)
    Kc = K
    if case == "three":
        pixels, points = pixels[:3], points[:3]
    elif case == "nan":
        pixels[5, 0] = np.nan
    elif case == "collinear":
        points = np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0]) + [0, 0, 5]
    elif case == "coincident":
        points = np.tile([1.0, 2.0, 5.0], (50, 1))
    elif case == "mismatch":
        points = points[:40]
    elif case == "bad_K":
        Kc = np.zeros((3, 3))
    result = estimate_pose(pixels, points, Kc)
    assert not result.success and result.T is None and result.n_inliers == 0
    assert reason in result.message


@pytest.mark.parametrize("setting", ["reference", "fast", "scored"])
def test_pure_outliers_leave_only_chance_inliers(setting):
    # like MATR, a RANSAC pose with a handful of chance inliers is returned; its inlier count shows it
    rng = np.random.default_rng(4)
    points = rng.normal(size=(300, 3)) + [0, 0, 5]
    pixels = rng.uniform([0, 0], [640, 480], (300, 2))
    result = estimate_pose(pixels, points, K, setting=setting, seed=0)
    assert result.n_inliers < 30 and result.n_inliers == int(result.inliers.sum())


def test_config_keys_are_strict():
    with pytest.raises(ValueError, match="iteratons"):
        PoseConfig.preset("reference", iteratons=10)
    with pytest.raises(ValueError, match="setting"):
        PoseConfig.preset("slow")
    with pytest.raises(ValueError, match="at least 4"):
        PoseConfig(min_correspondences=3)
    assert PoseConfig.preset("fast").refine and not PoseConfig.preset("reference").refine
    assert PoseConfig.preset("reference").iterations == 50000 and PoseConfig().reprojection_px == 8.0


def test_scored_setting_samples_the_best_scored_first():
    """With 97 % outliers and 40 USAC iterations, uniform sampling misses the pose; PROSAC on scores
    that rank the true matches first finds it, and its inlier mask is in the input's order."""
    pixels, points, T, outliers = scene(n=2000, outlier_share=0.97, seed=5)
    scores = np.where(outliers, 0.5, 0.9) + np.random.default_rng(0).uniform(0, 0.05, len(pixels))
    few = {"iterations": 40}
    uniform = estimate_pose(pixels, points, K, seed=0, config=PoseConfig.preset("fast", **few), scores=scores)
    scored = estimate_pose(pixels, points, K, seed=0, config=PoseConfig.preset("scored", **few), scores=scores)
    assert not uniform.success or translation_error(T, uniform.T) > 0.1
    assert scored.success and translation_error(T, scored.T) < 0.02
    assert scored.inliers[~outliers].mean() > 0.95 and scored.inliers[outliers].mean() < 0.05
    # without scores the setting samples uniformly, as `fast`
    plain = estimate_pose(pixels, points, K, seed=0, config=PoseConfig.preset("scored", **few))
    assert plain.success == uniform.success and (not plain.success or np.array_equal(plain.T, uniform.T))
