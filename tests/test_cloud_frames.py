"""No GT pose near the identity: every converter stores its clouds in the dataset's world frame (7-Scenes,
TUM, ScanNet) or, where that frame is a camera's (RGB-D v2, KITTI, plain RGB-D folders), in a seeded
random frame re-centred on the cloud; `source["cloud_frame"]` records it and world coordinates come back."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

import indoor_fixtures as fx
from gt_checks import assert_gt_right, check_projection
from i2pbench import geometry, synth
from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.cloudframe import random_frame
from i2pbench.convert.pipeline import prepare
from i2pbench.datasets.kitti import raw as kraw
from i2pbench.reader import read_samples
from i2pbench.validate import validate_data

LAYOUTS = {"7scenes": "world", "tum": "world", "rgbdv2": "random", "scannet": "world", "kitti": "random"}


def recorded(sample) -> np.ndarray:
    return np.array(sample.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)


def native_poses(converter, sample) -> np.ndarray:
    """The raw camera-to-world pose of a sample's image, read again from the raw files."""
    if converter.name == "kitti":
        seq = kraw.KittiSequence.open(converter.raw_root, sample.scene, "left")
        return seq.poses[sample.frame] @ geometry.invert(seq.calib.camera(seq.projection)[1])
    ref = next(r for r in converter.frame_refs(sample.scene, sample.sequence) if r.frame == sample.frame)
    return converter.load_frame(ref).T_world_cam


def assert_no_identity_and_world_recovered(converter, out: Path, frame: str) -> list:
    samples = read_samples(out)
    assert samples
    for s in samples:
        assert not geometry.is_near_identity(s.T_cam_from_cloud, 5.0, 0.05), s.sample_id
        assert s.source["cloud_frame"]["frame"] == frame and s.source["cloud_frame"]["world"] == converter.world
        # GT composed with the recorded transform is the raw camera pose: world coordinates come back
        np.testing.assert_allclose(geometry.invert(s.T_cam_from_cloud @ recorded(s)), native_poses(converter, s), atol=2e-5)
    report = validate_data(out)
    assert report.ok, report.errors[:3]
    return samples


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_no_converter_writes_a_near_identity_gt(layout, tmp_path):
    with threadpool_limits(1):
        synth.synthesize(tmp_path / "raw", layout, scenes=1, frames=3, seed=1)
    options = {"tum": {"undistort": False}, "kitti": {"fuse_scans": 1}}.get(layout, {})
    converter = CONVERTERS.get(layout)(tmp_path / "raw", options)
    config = PrepareConfig(fragment_frames=3, voxel=0.05 if layout == "kitti" else 0.015, min_overlap=0.1)
    prepare(converter, tmp_path / "fragment", config, progress=False)
    for s in assert_no_identity_and_world_recovered(converter, tmp_path / "fragment", LAYOUTS[layout]):
        if layout == "kitti":
            check_projection(s, max_colour_diff=60, min_share=0.8)
        elif layout == "scannet":
            check_projection(s, max_colour_diff=50)
        else:
            assert_gt_right(s, colour_tol=25.0)
    if layout != "kitti":  # single pairing used to be the identity for every sample
        prepare(converter, tmp_path / "single", PrepareConfig(pairing="single", voxel=0.03), progress=False)
        assert_no_identity_and_world_recovered(converter, tmp_path / "single", LAYOUTS[layout])


def test_rgbd_folder_trajectory_starting_at_the_identity(tmp_path):
    """A capture whose trajectory starts at the identity (as SLAM output does): its world is a camera's,
    so the clouds get a random frame, and single pairing too."""
    capture = tmp_path / "raw" / "desk"
    T0 = fx.pose_at(0)
    lines = []
    (capture / "color").mkdir(parents=True)
    for i in range(3):
        rgb, depth = fx.render(fx.pose_at(i), fx.K_RGBDV2)
        fx.write_png(capture / "color" / f"{i}.png", rgb)
        fx.write_png(capture / "depth" / f"{i}.png", np.round(depth * 1000).astype(np.uint16))
        rel = geometry.invert(T0) @ fx.pose_at(i)
        lines.append(" ".join(str(v) for v in (i, *rel[:3, 3], *Rotation.from_matrix(rel[:3, :3]).as_quat())))
    (capture / "trajectory.txt").write_text("\n".join(lines) + "\n")
    np.savetxt(capture / "K.txt", fx.K_RGBDV2)
    converter = CONVERTERS.get("rgbd-folder")(tmp_path / "raw")
    for pairing, out in (("fragment", tmp_path / "fragment"), ("single", tmp_path / "single")):
        prepare(converter, out, PrepareConfig(pairing=pairing, fragment_frames=3), progress=False)
        for s in assert_no_identity_and_world_recovered(converter, out, "random"):
            assert_gt_right(s)


def test_random_frames_are_seeded_and_re_centred():
    centre = np.array([1520.0, -340.0, 12.5])  # KITTI-like world coordinates
    a, b = random_frame(centre, "kitti/00/100", 0), random_frame(centre, "kitti/00/100", 0)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, random_frame(centre, "kitti/00/100", 1)) and not np.allclose(a, random_frame(centre, "kitti/00/101", 0))
    assert np.abs(geometry.transform(a, centre[None])).max() <= 1.0  # the centre lands within 1 m of the origin
    assert geometry.is_rigid(a, 1e-12)


def test_kitti_far_from_the_world_origin_keeps_float32_precision(tmp_path):
    """The same drive 3 km from the world origin gives the same clouds in camera coordinates to a few
    micrometres (points in world coordinates would be rounded to 0.24 mm in float32 there)."""
    with threadpool_limits(1):
        synth.synthesize(tmp_path / "raw", "kitti", scenes=1, frames=2, seed=2)
    far = tmp_path / "far"
    shutil.copytree(tmp_path / "raw", far)
    poses = np.loadtxt(far / "poses" / "00.txt", ndmin=2)
    poses[:, [3, 7, 11]] += [3000.0, -40.0, 2500.0]
    np.savetxt(far / "poses" / "00.txt", poses, fmt="%.9e")
    config = PrepareConfig(voxel=0.05, min_overlap=0.1)
    for raw, out in ((tmp_path / "raw", tmp_path / "near-out"), (far, tmp_path / "far-out")):
        prepare(CONVERTERS.get("kitti")(raw, {"fuse_scans": 1}), out, config, progress=False)
    for a, b in zip(read_samples(tmp_path / "near-out"), read_samples(tmp_path / "far-out")):
        cam_a = geometry.transform(a.T_cam_from_cloud, a.points.astype(np.float64))
        cam_b = geometry.transform(b.T_cam_from_cloud, b.points.astype(np.float64))
        assert np.abs(b.points).max() < 100 and np.abs(cam_a - cam_b).max() < 2e-5
