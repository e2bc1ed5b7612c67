"""`render-match` (render the cloud at the prior, SIFT/ORB-match it to the image, lift through the index
buffer): the renderer's buffers, registration quality against identity-prior through the runner, no
GT or depth use, and no crash without texture or points."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from i2pbench.config import ConfigError
from i2pbench.convert import PrepareConfig, CONVERTERS
from i2pbench.convert.pipeline import prepare
from i2pbench.geometry import perturb_pose, seed_for
from i2pbench.method import SampleView, create_method, view_fields
from i2pbench.methods.render_match import match_descriptors, render_cloud, resolve_features
from i2pbench.protocol import load_protocol
from i2pbench.reader import SampleReader
from i2pbench.runner import run_benchmark
from i2pbench.synth import synthesize

K = np.array([[100.0, 0.0, 9.5], [0.0, 100.0, 9.5], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """One synthetic 7-Scenes-layout room (textured walls and objects), 6-frame fragments: 6 test images."""
    base = tmp_path_factory.mktemp("render_match")
    synthesize(base / "raw", "7scenes", scenes=1, frames=12, seed=0)
    prepare(CONVERTERS.get("7scenes")(base / "raw"), base / "data", PrepareConfig(fragment_frames=6, stride=2), None, progress=False)
    return base / "data"


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    """The demo protocol (5 deg / 10 cm prior, RR at 5 cm), main prior level only, through the runner."""
    protocol = load_protocol("demo").with_options(sweep=[])
    outcome = run_benchmark(protocol, data, tmp_path_factory.mktemp("run") / "run", ["identity-prior", "render-match"])
    return {name: rows for name, rows in outcome.results.groupby("method")}


@pytest.fixture(scope="module")
def test_sample(data):
    return next(iter(SampleReader(data, splits=["test"])))


def prior_of(sample, rotation_deg=5.0, translation_m=0.1):
    return perturb_pose(sample.T_cam_from_cloud, rotation_deg, translation_m, np.random.default_rng(seed_for(sample.sample_id, 0)))


# ---------------------------------------------------------------- the renderer


def test_render_keeps_the_nearest_point_and_its_index():
    # Three points on the optical axis line of pixel (5, 5): the nearest (index 1) must win; a far point
    # alone at pixel (14, 14); splat radius 1 paints 3x3 squares.
    points = np.array([[-0.045, -0.045, 1.0], [-0.0225, -0.0225, 0.5], [-0.09, -0.09, 2.0], [0.045, 0.045, 1.0]])
    colors = np.array([[10, 10, 10], [200, 0, 0], [0, 200, 0], [0, 0, 200]], np.uint8)
    r = render_cloud(points, colors, K, 20, 20, splat_radius=1, hole_fill_px=0)
    assert r.index[5, 5] == 1 and r.depth[5, 5] == pytest.approx(0.5)
    assert (r.index[4:7, 4:7] == 1).all() and (r.image[4:7, 4:7] == [200, 0, 0]).all()
    assert r.index[14, 14] == 3 and (r.index[13:16, 13:16] == 3).all()
    assert r.index[9, 9] == -1 and np.isinf(r.depth[9, 9]) and (r.index >= 0).sum() == 18


def test_hole_filling_paints_but_does_not_lift():
    # A 10x10 block of points with one missing: the hole is painted with its neighbours' colour but its
    # index stays empty, so no keypoint there is lifted to a point.
    v, u = np.mgrid[5:15, 5:15]
    keep = ~((u == 9) & (v == 9))
    z = np.ones(keep.sum())
    points = np.stack([(u[keep] - K[0, 2]) / K[0, 0], (v[keep] - K[1, 2]) / K[1, 1], z], 1)
    colors = np.full((len(points), 3), 90, np.uint8)
    r = render_cloud(points, colors, K, 20, 20, splat_radius=0, hole_fill_px=1)
    assert r.index[9, 9] == -1 and r.painted[9, 9] and (r.image[9, 9] == 90).all()
    assert not r.painted[0, 0] and r.painted.sum() == 100


def test_ratio_test_and_mutual_check():
    # a0 and a1 both prefer b0 (clearly: ratio test passes), but b0 prefers a1: the mutual check drops a0.
    # a2 sits halfway between b1 and b2: ambiguous, the ratio test drops it.
    a = np.array([[0.0, 0.0], [1.0, 0.0], [20.0, 0.0]], np.float32)
    b = np.array([[0.6, 0.0], [10.0, 0.0], [30.0, 0.0]], np.float32)
    ia, ib, scores = match_descriptors(a, b, cv2.NORM_L2, ratio=0.8, mutual=False)
    assert ia.tolist() == [0, 1] and ib.tolist() == [0, 0]
    np.testing.assert_allclose(scores, [1 - 0.6 / 10.0, 1 - 0.4 / 9.0], rtol=1e-5)
    ia, ib, _ = match_descriptors(a, b, cv2.NORM_L2, ratio=0.8, mutual=True)
    assert ia.tolist() == [1] and ib.tolist() == [0]


def test_features_fall_back_to_orb_without_sift(monkeypatch):
    assert resolve_features("auto") == "sift"
    monkeypatch.delattr(cv2, "SIFT_create")
    assert resolve_features("auto") == "orb"
    with pytest.raises(ConfigError, match="no SIFT"):
        resolve_features("sift")


# ---------------------------------------------------------------- registration through the runner


def test_runs_through_the_runner_without_touching_ground_truth(run):
    # The runner hands render-match a SampleView, whose T_cam_from_cloud / edges raise LeakError: every
    # sample scoring status ok proves it never read them.
    rows = run["render-match"]
    assert len(rows) == 6 and (rows["status"] == "ok").all() and not rows["privileged"].any()
    for stage in ("render", "features", "match", "iterate_pose"):
        assert (rows[f"time_{stage}_s"] > 0).all()
    assert (rows["n_corr"] >= 20).all() and (rows["pose_source"] == "estimated").all()


def test_recovers_the_pose_far_better_than_the_prior(run):
    ours, prior = run["render-match"], run["identity-prior"]
    # The prior is 5 deg off (RRE does not depend on the cloud's frame; RTE does, since clouds are no
    # longer stored in a camera's frame: a 5-degree error moves t by its lever arm too).
    assert prior["RR"].mean() == 0.0 and prior["RRE"].median() == pytest.approx(5.0, abs=1e-3)
    # Measured: RR 1.0, median RTE 0.9 cm and RRE 0.23 deg (the prior: 10 cm, 5 deg).
    assert ours["RR"].mean() >= 5 / 6
    assert ours["RTE"].median() < 0.03 and ours["RRE"].median() < 1.0


def test_most_correspondences_are_inliers(run):
    rows = run["render-match"]
    assert rows["IR"].mean() > 0.7  # measured 0.87, min 0.77 (IR at 5 cm under the GT pose)
    assert rows["IR"].min() > 0.5


# ---------------------------------------------------------------- what it may use, and degenerate input


def test_does_not_use_the_image_depth(test_sample):
    prior = prior_of(test_sample)
    method = create_method("render-match")
    with_depth = method.predict(SampleView(view_fields(test_sample, {"depth"})), prior)
    without = method.predict(SampleView(view_fields(test_sample, set())), prior)
    assert SampleView(view_fields(test_sample, set())).depth is None
    assert len(with_depth.pixels) > 0
    np.testing.assert_array_equal(with_depth.pixels, without.pixels)
    np.testing.assert_array_equal(with_depth.points, without.points)


def test_orb_features_also_register(test_sample):
    pred = create_method("render-match", {"features": "orb", "iterations": 1}).predict(SampleView(view_fields(test_sample, set())), prior_of(test_sample))
    assert len(pred.pixels) >= 20 and pred.scores.min() >= 0 and pred.scores.max() <= 1


@pytest.mark.parametrize("kind", ["empty", "textureless"])
def test_no_points_or_no_texture_gives_no_correspondences(test_sample, kind):
    if kind == "empty":
        sample = replace(test_sample, points=np.zeros((0, 3), np.float32), colors=np.zeros((0, 3), np.uint8))
    else:  # one grey for every point: the rendering has no keypoints
        sample = replace(test_sample, colors=np.full_like(test_sample.colors, 128))
    pred = create_method("render-match").predict(SampleView(view_fields(sample, set())), prior_of(sample))
    assert pred.pixels.shape == (0, 2) and pred.points.shape == (0, 3) and len(pred.scores) == 0


def test_config_is_strict():
    with pytest.raises(ConfigError, match="'ratios'"):
        create_method("render-match", {"ratios": 0.8})
    with pytest.raises(ConfigError, match="features"):
        create_method("render-match", {"features": "surf"})
    with pytest.raises(ConfigError, match="iterations"):
        create_method("render-match", {"iterations": 0})
