"""The `prepare` machinery and the 7-Scenes, TUM RGB-D and RGB-D Scenes v2 converters: on analytic
native-layout fixtures (tests/indoor_fixtures.py), on `i2pbench synth` output, and on ../shared/realdata."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp

import indoor_fixtures as fx
from gt_checks import assert_gt_right
from i2pbench.config import ConfigError
from i2pbench.convert import CONVERTERS, ConversionError, Converter, FrameRef, PrepareConfig
from i2pbench.errors import PluginError
from i2pbench.executor import ExecutorConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.convert.tasks import TaskRunner
from i2pbench.convert.registration import register_depth, register_depth_by_points
from i2pbench.frames import RGBDFrame
from i2pbench.geometry import backproject, invert, pixel_index, project, transform
from i2pbench.reader import read_samples
from i2pbench.sample import edges_array
from i2pbench.store import read_manifest

try:
    from i2pbench.validate import validate_data
except ImportError:  # the lead's validator is not there yet
    validate_data = None

FAST = dict(fragment_frames=4)


def assert_valid(root: Path) -> None:
    if validate_data is None:
        pytest.skip("i2pbench.validate.validate_data is not available")
    report = validate_data(root)
    assert report.ok, report.errors[:5]


@pytest.fixture(scope="module")
def out7(raw7, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out7")
    prepare(CONVERTERS.get("7scenes")(raw7), out, PrepareConfig(**FAST), progress=False)
    return out


@pytest.fixture(scope="module")
def rawtum(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rawtum")
    fx.write_tum(root, frames=6)
    return root


@pytest.fixture(scope="module")
def rawv2(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rawv2")
    fx.write_rgbdv2(root, scenes=(2, 9, 12), frames=2, ply_for=(12,))
    return root


# --- machinery ---------------------------------------------------------------------------------------


def test_register_depth_reprojects_with_nearest_wins():
    K_d, K_c = fx.K_7S_DEPTH, fx.K_7S_COLOUR
    depth = np.full((480, 640), 2.0, np.float32)
    depth[200:280, 300:340] = 1.0  # a near block in front of the 2 m wall
    reg = register_depth(depth, K_d, K_c, 640, 480)
    # f 585 -> 525 shrinks the depth image about the centre: the colour border is not covered.
    assert reg[240, 320] == 1.0 and reg[240, 100] == 2.0
    assert reg[240, 5] == 0 and reg[5, 320] == 0
    edge = int(np.ceil(320 - 320 * 525 / 585))
    assert (reg[240, edge + 1 : 640 - edge - 1] > 0).all()
    # The block lands where the colour camera sees it: u = 320 + (u_d - 320) * 525 / 585.
    cols = np.nonzero(reg[240] == 1.0)[0]
    assert abs(cols.min() - (320 + (300 - 320) * 525 / 585)) <= 1 and abs(cols.max() - (320 + (339 - 320) * 525 / 585)) <= 1
    # An extrinsic shifts it: 5 cm to the right at 1 m is 26 px at f = 525.
    shifted = register_depth(depth, K_d, K_c, 640, 480, np.array([[1, 0, 0, 0.05], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    assert abs(np.nonzero(shifted[240] == 1.0)[0].min() - cols.min() - 26) <= 1
    # The cached pixel map of rotation-only extrinsics gives what back-projecting every point gives.
    R = np.eye(4)
    R[:3, :3] = Rotation.from_euler("xyz", [2, -3, 1], degrees=True).as_matrix()
    _, rendered = fx.render(fx.pose_at(1), K_d)
    fast, slow = register_depth(rendered, K_d, K_c, 640, 480, R), register_depth_by_points(rendered, K_d, K_c, 640, 480, R)
    assert (fast > 0).mean() > 0.75 and np.mean(np.abs(fast - slow) < 1e-5) > 0.999


def test_voxel_grid_accumulates_exactly():
    from i2pbench.convert.cloud import VoxelGrid, voxel_downsample

    rng = np.random.default_rng(0)
    points = rng.uniform(-0.3, 0.3, (20000, 3)).astype(np.float32)
    colours = rng.integers(0, 256, (20000, 3)).astype(np.uint8)
    once = voxel_downsample(points, colours, 0.05)
    grid = VoxelGrid(0.05)
    for chunk in np.array_split(np.arange(20000), 3):
        grid.add(points[chunk], colours[chunk])
    np.testing.assert_array_equal(grid.result()[0], once[0])
    np.testing.assert_array_equal(grid.result()[1], once[1])
    cells = np.floor(once[0] / 0.05).astype(int)
    assert len(np.unique(cells, axis=0)) == len(once[0]) == len(np.unique(np.floor(points / 0.05).astype(int), axis=0))
    member = (np.floor(points / 0.05).astype(int) == cells[0]).all(axis=1)  # first voxel, by brute force
    np.testing.assert_allclose(once[0][0], points[member].mean(axis=0), atol=1e-6)
    np.testing.assert_array_equal(once[1][0], np.round(colours[member].mean(axis=0)).astype(np.uint8))


def test_config_and_options_reject_unknown_keys(raw7):
    with pytest.raises(ConfigError, match="voxels"):
        PrepareConfig.from_dict({"voxels": 0.01})
    with pytest.raises(ConfigError, match="pairing"):
        PrepareConfig.from_dict({"pairing": "triple"})
    with pytest.raises(ConfigError, match="cloud"):
        CONVERTERS.get("rgbdv2")(raw7, {"cloud": "mesh"})
    with pytest.raises(ConfigError, match="colour"):
        CONVERTERS.get("7scenes")(raw7, {"colour": "x"})
    with pytest.raises(PluginError, match="unknown dataset 'sevenscenes'; known: .*7scenes"):
        CONVERTERS.get("sevenscenes")


# --- 7-Scenes ----------------------------------------------------------------------------------------


def test_sevenscenes_samples_splits_and_gt(raw7, out7):
    samples = read_samples(out7)
    assert sorted(s.sample_id for s in samples) == sorted(f"7scenes/room/seq-0{k}/{i}" for k in (1, 2) for i in range(4))
    assert {s.sequence: s.split for s in samples} == {"seq-01": "train", "seq-02": "test"}
    for s in samples:
        assert s.image.shape == (480, 640, 3) and s.depth.dtype == np.uint16 and s.depth_scale == 1000.0
        np.testing.assert_allclose(s.intrinsics, fx.K_7S_COLOUR)
        assert len(s.points) > 10_000 and s.overlap > 0.5
        assert s.source["cloud"]["fused_frames"] == [0, 1, 2, 3] and s.source["raw_files"]["pose"].endswith(f"frame-{s.frame:06d}.pose.txt")
        assert_gt_right(s)
    # The depth is the colour camera's: z-depth rendered with K_colour, up to the 1 mm quantisation.
    s = samples[0]
    _, truth = fx.render(fx.pose_at(s.frame, 1), fx.K_7S_COLOUR)
    valid = s.depth > 0
    assert valid.mean() > 0.7 and np.median(np.abs(s.depth_m[valid] - truth[valid])) < 0.002
    # format_version 2: each sequence is one 4-frame fragment whose cloud is stored once for its 4 images.
    import pyarrow.parquet as pq

    clouds = pq.read_table(out7 / "7scenes" / "room" / "clouds-00000.parquet", columns=["n_points"])
    assert sorted(clouds["n_points"].to_pylist()) == sorted(len(x.points) for x in samples if x.frame == 0)
    # Voxel grid: no two points closer than the voxel size would allow after averaging.
    nn = cKDTree(s.points).query(s.points, k=2)[0][:, 1]
    assert np.percentile(nn, 5) > 0.003
    assert_valid(out7)


def test_single_pairing_is_in_the_world_frame_and_resumes(raw7, tmp_path):
    conv = CONVERTERS.get("7scenes")(raw7)
    summary = prepare(conv, tmp_path, PrepareConfig(pairing="single", stride=2), progress=False)
    samples = read_samples(tmp_path)
    assert sorted(s.frame for s in samples) == [0, 0, 2, 2] and summary.n_samples == 4
    for s in samples:  # the cloud is the image's own depth, stored in 7-Scenes' world frame: GT = inv(pose)
        assert s.source["cloud_frame"]["frame"] == "world"
        np.testing.assert_allclose(s.T_cam_from_cloud, invert(fx.pose_at(s.frame, int(s.sequence[-1]))), atol=1e-6)
        assert s.source["cloud"]["fused_frames"] == [s.frame]
        assert_gt_right(s)
    again = prepare(conv, tmp_path, PrepareConfig(pairing="single", stride=2), progress=False)
    assert again.reused == ["room"] and again.n_samples == 0
    with pytest.raises(ConversionError, match="voxel"):
        prepare(conv, tmp_path, PrepareConfig(pairing="single", stride=2, voxel=0.03), progress=False)
    redo = prepare(conv, tmp_path, PrepareConfig(pairing="single", stride=2, voxel=0.03), overwrite=True, progress=False)
    assert redo.n_samples == 4 and len(read_samples(tmp_path)[0].points) < len(samples[0].points)


def test_max_points_cap_is_seeded(raw7, tmp_path):
    conv = CONVERTERS.get("7scenes")(raw7)
    a = prepare(conv, tmp_path / "a", PrepareConfig(pairing="single", stride=4, max_points=5000), scenes=["room"], progress=False)
    b = prepare(conv, tmp_path / "b", PrepareConfig(pairing="single", stride=4, max_points=5000), progress=False)
    sa, sb = read_samples(tmp_path / "a"), read_samples(tmp_path / "b")
    assert a.n_samples == b.n_samples == 2
    for x, y in zip(sa, sb):
        assert len(x.points) == 5000 and x.source["cloud"]["capped_from"] > 5000
        np.testing.assert_array_equal(x.points, y.points)
    with pytest.raises(ConversionError, match="not found; found: room"):
        prepare(conv, tmp_path / "c", PrepareConfig(), scenes=["kitchen"], progress=False)


def test_two_workers_write_the_same_samples(raw7, out7, tmp_path):
    prepare(CONVERTERS.get("7scenes")(raw7), tmp_path, PrepareConfig(**FAST), progress=False, executor=ExecutorConfig("process", 2))
    one, two = read_samples(out7), read_samples(tmp_path)
    assert [s.sample_id for s in one] == [s.sample_id for s in two]
    for x, y in zip(one, two):
        np.testing.assert_array_equal(x.points, y.points)
        np.testing.assert_array_equal(x.depth, y.depth)
        np.testing.assert_array_equal(x.T_cam_from_cloud, y.T_cam_from_cloud)


def damaged_copy(raw7: Path, dest: Path) -> dict[str, str]:
    """A copy of raw7 with one defect per frame, plus a scene whose only fragment has no valid depth;
    returns the expected skip reason of each damaged frame."""
    shutil.copytree(raw7, dest)
    seq1, seq2 = dest / "room" / "seq-01", dest / "room" / "seq-02"
    (seq1 / "frame-000001.pose.txt").unlink()
    data = (seq1 / "frame-000002.color.png").read_bytes()
    (seq1 / "frame-000002.color.png").write_bytes(data[: len(data) // 3])
    text = (seq2 / "frame-000001.pose.txt").read_text().replace("1.0000000e+000", "nan", 1)
    (seq2 / "frame-000001.pose.txt").write_text(text)
    fx.write_png(seq2 / "frame-000002.depth.png", np.full((240, 320), 1500, np.uint16))
    data = (seq2 / "frame-000003.depth.png").read_bytes()
    (seq2 / "frame-000003.depth.png").write_bytes(data[:200])
    fx.write_7scenes(dest, "void", {1: "test"}, frames=2)
    for png in (dest / "void" / "seq-01").glob("*.depth.png"):
        fx.write_png(png, np.full((480, 640), 65535, np.uint16))
    return {
        "seq-01/1": "missing_pose", "seq-01/2": "unreadable_image", "seq-02/1": "nonfinite_pose",
        "seq-02/2": "depth_size", "seq-02/3": "unreadable_image", "void:seq-01/0": "empty_fragment", "void:seq-01/1": "empty_fragment",
    }


def test_bad_frames_are_skipped_logged_and_counted(raw7, tmp_path, caplog):
    raw = tmp_path / "raw"
    expected = damaged_copy(raw7, raw)
    summary = prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", PrepareConfig(**FAST), progress=False)
    manifest = read_manifest(tmp_path / "out" / "7scenes")
    got = {f"{'' if scene == 'room' else scene + ':'}{e['frame']}": e["reason"] for scene, entry in manifest["scenes"].items() for e in entry["skipped_frames"]}
    assert got == expected
    paths = {e["frame"]: e["path"] for e in manifest["scenes"]["room"]["skipped_frames"]}
    assert paths["seq-01/1"].endswith("seq-01/frame-000001.pose.txt") and paths["seq-02/2"].endswith("seq-02/frame-000002.depth.png")
    assert manifest["scenes"]["room"]["skipped"] == {"missing_pose": 1, "unreadable_image": 2, "nonfinite_pose": 1, "depth_size": 1}
    assert summary.written["room"] == {"train": 2, "test": 1} and summary.written["void"] == {}
    ids = sorted(s.sample_id for s in read_samples(tmp_path / "out"))
    assert ids == ["7scenes/room/seq-01/0", "7scenes/room/seq-01/3", "7scenes/room/seq-02/0"]
    assert "frame-000002.color.png" in caplog.text
    assert_valid(tmp_path / "out")


def test_strict_stops_and_writes_nothing_for_the_scene(raw7, tmp_path):
    raw = tmp_path / "raw"
    damaged_copy(raw7, raw)
    with pytest.raises(ConversionError, match=r"--strict: room/seq-01 frame 1 \(.*frame-000001.pose.txt\): missing_pose"):
        prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", PrepareConfig(strict=True, **FAST), progress=False)
    assert not list((tmp_path / "out" / "7scenes").rglob("*.parquet*"))
    manifest = read_manifest(tmp_path / "out" / "7scenes")
    assert manifest is None or "room" not in manifest["scenes"]


def test_interrupted_run_leaves_no_partial_part_and_resumes(raw7, out7, tmp_path, monkeypatch):
    raw = tmp_path / "raw"
    shutil.copytree(raw7 / "room" / "seq-01", raw / "room" / "seq-01")
    for split_file in ("TrainSplit.txt", "TestSplit.txt"):
        shutil.copy(raw7 / "room" / split_file, raw / "room" / split_file)
    fx.write_7scenes(raw, "annex", {1: "train"}, frames=2)
    conv = CONVERTERS.get("7scenes")(raw)
    calls = {"n": 0}
    original = TaskRunner.__call__

    def flaky(self, task):
        calls["n"] += 1
        if calls["n"] == 2:  # annex (one task) is done, room fails in its first task
            raise KeyboardInterrupt("simulated interruption")
        return original(self, task)

    monkeypatch.setattr(TaskRunner, "__call__", flaky)
    with pytest.raises(KeyboardInterrupt):
        prepare(conv, tmp_path / "out", PrepareConfig(**FAST), progress=False)
    dataset = tmp_path / "out" / "7scenes"
    assert list(read_manifest(dataset)["scenes"]) == ["annex"]
    assert not (dataset / "room").exists() or not list((dataset / "room").iterdir())  # no part, no temporary file
    monkeypatch.setattr(TaskRunner, "__call__", original)
    summary = prepare(conv, tmp_path / "out", PrepareConfig(**FAST), progress=False)
    assert summary.reused == ["annex"] and summary.written == {"room": {"train": 4}}
    rerun = {s.sample_id: s for s in read_samples(tmp_path / "out", scenes="room")}
    clean = {s.sample_id: s for s in read_samples(out7) if s.sequence == "seq-01"}
    assert rerun.keys() == clean.keys()
    for sid, s in clean.items():
        np.testing.assert_array_equal(rerun[sid].points, s.points)
    assert_valid(tmp_path / "out")


def test_segmenter_hook_gets_the_fused_frames(raw7, tmp_path, monkeypatch):
    seen = []

    def annotate(sample, frames):
        tree = cKDTree(sample.points)
        for f in frames:  # every contributing frame's depth, moved by T_cloud_cam, lies on the cloud
            cam, _ = backproject(f.depth_m, f.K)
            seen.append((sample.frame, f.frame, float(np.median(tree.query(transform(f.T_cloud_cam, cam[::50]))[0]))))
        sample.seg2d = np.ones(sample.image.shape[:2], np.uint16)
        sample.seg3d = np.zeros(len(sample.points), np.int32)
        sample.edges = edges_array([1], [0], [0.5])
        return sample

    prepare(CONVERTERS.get("7scenes")(raw7), tmp_path, PrepareConfig(segmenter="fake", **FAST), scenes=["room"], progress=False, annotator=lambda: annotate)
    assert len(seen) == 32 and {(s, f) for s, f, _ in seen} == {(s, f) for s in range(4) for f in range(4)}
    assert max(d for _, _, d in seen) < 0.01
    samples = read_samples(tmp_path)
    assert all(s.seg2d is not None and len(s.edges) == 1 for s in samples)
    assert_valid(tmp_path)


class RoomAt960(Converter):
    """A converter whose colour and depth come at 960x720 (K scaled by 1.5), to test the resize."""

    name = "room960"

    def discover_scenes(self):
        return ["room"]

    def scene_sequences(self, scene):
        return ["seq"]

    def split_of(self, scene, sequence):
        return "test"

    def frame_refs(self, scene, sequence):
        return [FrameRef(scene, sequence, i, {"image": str(self.raw_root / f"{i}.png")}) for i in range(2)]

    def load_frame(self, ref):
        K = np.array([[787.5, 0, 480.25], [0, 787.5, 360.25], [0, 0, 1]])
        rgb, depth = fx.render(fx.pose_at(ref.frame), K, 960, 720)
        return RGBDFrame(ref.sequence, ref.frame, rgb, depth, K, fx.pose_at(ref.frame), dict(ref.files))


def test_resize_updates_intrinsics(tmp_path):
    prepare(RoomAt960(tmp_path), tmp_path / "out", PrepareConfig(fragment_frames=2), progress=False)
    samples = read_samples(tmp_path / "out")
    assert len(samples) == 2
    for s in samples:
        assert s.image.shape == (480, 640, 3) and s.depth.shape == (480, 640)
        # (u + 0.5) * s - 0.5 keeps pixel centres: 787.5 * 2/3 = 525, (480.25 + 0.5) * 2/3 - 0.5 = 320.
        np.testing.assert_allclose(s.intrinsics, fx.K_7S_COLOUR)
        assert s.source["resize"]["from"] == [960, 720] and s.source["resize"]["to"] == [640, 480]
        assert_gt_right(s)
    assert_valid(tmp_path / "out")


# --- TUM RGB-D ---------------------------------------------------------------------------------------


def test_tum_associates_skips_and_poses(rawtum, tmp_path):
    summary = prepare(CONVERTERS.get("tum")(rawtum), tmp_path, PrepareConfig(fragment_frames=6), progress=False)
    samples = read_samples(tmp_path)
    assert [s.frame for s in samples] == [0, 1, 3, 4] and {s.split for s in samples} == {"test"}
    assert summary.skipped["freiburg3_room"] == {"no_depth": 1, "missing_pose": 1}
    entries = {e["frame"]: e for e in read_manifest(tmp_path / "tum")["scenes"]["freiburg3_room"]["skipped_frames"]}
    assert entries["freiburg3_room/2"]["reason"] == "no_depth" and entries["freiburg3_room/2"]["path"].endswith(f"rgb/{fx.TUM_T0 + 0.2:.6f}.png")
    assert entries["freiburg3_room/5"]["path"].endswith("groundtruth.txt")
    for s in samples:
        np.testing.assert_allclose(s.intrinsics, fx.K_TUM_FR3)
        assert s.depth_scale == 5000.0 and s.source["timestamp"] == pytest.approx(fx.TUM_T0 + 0.1 * s.frame)
        assert s.source["timestamps"]["depth_timestamp"] - s.source["timestamp"] == pytest.approx(0.005, abs=1e-6)
        assert_gt_right(s)
    assert_valid(tmp_path)


def test_prepare_command(rawtum, tmp_path):
    from typer.testing import CliRunner

    from i2pbench.cli import app

    runner = CliRunner()
    base = ["prepare", "tum", "--raw", str(rawtum), "--out", str(tmp_path), "--quiet", "--fragment-frames", "6"]
    strict = runner.invoke(app, [*base, "--strict"])
    assert strict.exit_code == 1 and "no_depth" in strict.output and f"rgb/{fx.TUM_T0 + 0.2:.6f}.png" in strict.output
    assert not list(tmp_path.rglob("*.parquet"))
    bad = runner.invoke(app, [*base, "--undistort", "maybe"])
    assert bad.exit_code == 2 and "maybe" in bad.output
    helped = runner.invoke(app, ["prepare", "tum", "--help"])
    assert helped.exit_code == 0 and "--undistort" in helped.output and "remap fr1/fr2" in helped.output  # from TumOptions
    assert "--fuse-scans" not in helped.output and "--fuse-scans" in runner.invoke(app, ["prepare", "kitti", "--help"]).output
    ok = runner.invoke(app, base)
    assert ok.exit_code == 0, ok.output
    assert "4 samples written" in ok.output and "'no_depth': 1" in ok.output and "'missing_pose': 1" in ok.output
    assert json.loads((tmp_path / "tum" / "manifest.json").read_text())["parameters"]["fragment_frames"] == 6


def test_tum_fr1_is_undistorted(tmp_path):
    from i2pbench.datasets.tum.converter import INTRINSICS

    (fx1, fy1, cx1, cy1), dist = INTRINSICS[1]
    K1 = np.array([[fx1, 0, cx1], [0, fy1, cy1], [0, 0, 1]])
    fx.write_tum(tmp_path, "rgbd_dataset_freiburg1_room", frames=2, K=K1, dist=np.array(dist))
    errors = {}
    for undistort in (True, False):
        conv = CONVERTERS.get("tum")(tmp_path, {"undistort": undistort})
        frame = conv.load_frame(conv.frame_refs("freiburg1_room", "freiburg1_room")[0])
        _, pinhole = fx.render(fx.pose_at(0), K1)
        valid = frame.depth_m > 0
        errors[undistort] = float(np.percentile(np.abs(frame.depth_m[valid] - pinhole[valid]), 90))
        assert frame.extra["undistorted"] is undistort
    # Undistorted, the depth is the pinhole camera's up to the remap's pixel snapping (90th percentile
    # 0.3 mm here); left distorted, the periphery is off by centimetres.
    assert errors[True] < 0.003 and errors[False] > 10 * errors[True], errors


def test_tum_association_is_one_to_one():
    from i2pbench.datasets.tum.converter import associate, nearest

    a = np.array([0.0, 0.010, 0.1, 0.3])
    b = np.array([0.004, 0.012, 0.115, 0.5])
    assert associate(a, b, 0.02).tolist() == [0, 1, 2, -1]
    assert associate(np.array([0.0, 0.001]), np.array([0.0005]), 0.02).tolist() in ([0, -1], [-1, 0])
    assert nearest(np.array([-1.0, 0.006, 0.49]), b, 0.02).tolist() == [-1, 0, 3]


def test_tum_real_groundtruth_parses_and_associates(realdata, tmp_path):
    from i2pbench.datasets.tum.converter import read_groundtruth

    gt_file = realdata / "tum_rgbd" / "evo_testdata_fr1_xyz_groundtruth" / "rgbd_dataset_freiburg1_xyz" / "groundtruth.txt"
    stamps, poses = read_groundtruth(gt_file)
    assert len(stamps) == 3000 and stamps[0] == pytest.approx(1305031098.6659) and stamps[-1] == pytest.approx(1305031128.7555)
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-3)
    folder = tmp_path / "rgbd_dataset_freiburg1_xyz"
    folder.mkdir()
    shutil.copy(gt_file, folder / "groundtruth.txt")
    rgb = 1305031102.175304 - 4.0 + np.arange(0, 40) / 30.0 * 3  # starts before the ground truth
    (folder / "rgb.txt").write_text("# a\n# b\n# c\n" + "".join(f"{t:.6f} rgb/{t:.6f}.png\n" for t in rgb))
    (folder / "depth.txt").write_text("# a\n# b\n# c\n" + "".join(f"{t + 0.007:.6f} depth/{t + 0.007:.6f}.png\n" for t in rgb))
    conv = CONVERTERS.get("tum")(tmp_path)
    np.testing.assert_allclose(conv.camera("freiburg1_xyz")[0][0], [517.3, 0, 318.6])
    refs = conv.frame_refs("freiburg1_xyz", "freiburg1_xyz")
    with_pose = [r for r in refs if r.info["pose"] is not None]
    assert all(r.info["timestamp"] < stamps[0] for r in refs if r.info["pose"] is None)
    assert len(with_pose) == sum(rgb >= stamps[0]) > 20
    for r in with_pose:  # interpolated between the two bracketing ground-truth poses
        t = r.info["timestamp"]
        k = int(np.searchsorted(stamps, t))
        assert r.info["pose_timestamps"] == [stamps[k - 1], stamps[k]] and stamps[k - 1] <= t <= stamps[k]
        alpha = (t - stamps[k - 1]) / (stamps[k] - stamps[k - 1])
        np.testing.assert_allclose(r.info["pose"][:3], (1 - alpha) * poses[k - 1, :3] + alpha * poses[k, :3], atol=1e-12)
        expected = Slerp([0, 1], Rotation.from_quat(poses[k - 1 : k + 1, 3:]))(alpha)
        assert (Rotation.from_quat(r.info["pose"][3:]) * expected.inv()).magnitude() < 1e-9
        assert r.info["depth_timestamp"] == pytest.approx(r.info["timestamp"] + 0.007)


# --- RGB-D Scenes v2 ---------------------------------------------------------------------------------


def test_rgbdv2_splits_depth_scale_and_gt(rawv2, tmp_path):
    summary = prepare(CONVERTERS.get("rgbdv2")(rawv2), tmp_path, PrepareConfig(**FAST), progress=False)
    assert summary.written == {"scene_02": {"train": 2}, "scene_09": {"val": 2}, "scene_12": {"test": 2}}
    for s in read_samples(tmp_path):
        assert s.depth_scale == 10000.0
        np.testing.assert_allclose(s.intrinsics, fx.K_RGBDV2)
        number = int(s.scene[-2:])
        _, truth = fx.render(fx.pose_at(2 * s.frame, number), fx.K_RGBDV2)
        assert np.abs(s.depth_m - truth).max() < 1e-4  # stored losslessly at 0.1 mm
        assert_gt_right(s)
    assert_valid(tmp_path)


def test_rgbdv2_scene_ply_crop(rawv2, tmp_path):
    conv = CONVERTERS.get("rgbdv2")(rawv2, {"cloud": "scene-ply"})
    prepare(conv, tmp_path, PrepareConfig(pairing="single"), scenes=["scene_12"], progress=False)
    samples = read_samples(tmp_path)
    assert len(samples) == 2
    for s in samples:
        assert s.source["cloud"]["scene_ply"].endswith("pc/12.ply") and s.source["cloud"]["ply_points_in_frusta"] > 1000
        uv, z = project(transform(s.T_cam_from_cloud, s.points.astype(np.float64)), s.intrinsics)
        inside = pixel_index(uv, 640, 480)[2]
        assert inside.mean() > 0.99 and (z > 0).all()  # cropped to the frustum
        assert_gt_right(s)
    with pytest.raises(ConversionError, match="02.ply"):
        prepare(conv, tmp_path / "b", PrepareConfig(pairing="single"), scenes=["scene_02"], progress=False)


# --- `i2pbench synth` output ----------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["7scenes", "tum", "rgbdv2"])
def test_converters_on_synth(layout, tmp_path):
    from threadpoolctl import threadpool_limits

    from i2pbench import synth

    with threadpool_limits(1):
        synth.synthesize(tmp_path / "raw", layout, scenes=1, frames=2, seed=0)
    meta = json.loads((tmp_path / "raw" / "synth.json").read_text())
    options = {"tum": {"undistort": False}}.get(layout, {})  # synth renders fr1 as an ideal pinhole
    summary = prepare(CONVERTERS.get(layout)(tmp_path / "raw", options), tmp_path / "out", PrepareConfig(**FAST), progress=False)
    samples = read_samples(tmp_path / "out")
    frames = 2 * len(meta["scenes"][0].get("sequences", [None]))
    skipped = sum(sum(c.values()) for c in summary.skipped.values())
    assert summary.n_samples == len(samples) == frames - skipped and len(samples) >= frames - 1
    if layout == "7scenes":
        splits = {seq: "train" for seq in meta["scenes"][0]["train_sequences"]} | {seq: "test" for seq in meta["scenes"][0]["test_sequences"]}
        assert {s.sequence: s.split for s in samples} == splits
    for s in samples:
        assert_gt_right(s, colour_tol=25.0)
    assert_valid(tmp_path / "out")


# --- real samples ----------------------------------------------------------------------------------------


def world_cloud(frame: RGBDFrame, step: int = 1, T: np.ndarray | None = None) -> np.ndarray:
    """Every step-th depth pixel of a frame moved into the world by its pose (or by T)."""
    points, _ = backproject(frame.depth_m[::step, ::step], np.diag([1 / step, 1 / step, 1.0]) @ frame.K)
    return transform(frame.T_world_cam if T is None else T, points.astype(np.float64))


def median_nn(a: np.ndarray, b: np.ndarray) -> float:
    """Median distance from every 16th point of a to its nearest neighbour in b."""
    return float(np.median(cKDTree(b).query(a[::16])[0]))


def test_real_sevenscenes_frames_fuse(realdata, tmp_path):
    conv = CONVERTERS.get("7scenes")(realdata / "7scenes")
    assert conv.discover_scenes() == ["stairs"] and conv.split_of("stairs", "seq-02") == "train"
    frames = {(r.sequence, r.frame): conv.load_frame(r) for seq in conv.scene_sequences("stairs") for r in conv.frame_refs("stairs", seq)}
    assert len(frames) == 4
    clouds = {k: world_cloud(f) for k, f in frames.items()}
    same_seq = median_nn(clouds["seq-01", 0], clouds["seq-01", 2])
    other_seq = median_nn(clouds["seq-01", 0], clouds["seq-02", 0])
    a, b = frames["seq-01", 0], frames["seq-02", 0]  # control: poses read as world-to-camera
    inverted = median_nn(world_cloud(a, T=invert(a.T_world_cam)), world_cloud(b, T=invert(b.T_world_cam)))
    print(f"7-Scenes stairs median NN: seq-01 f0-f2 {same_seq * 1000:.1f} mm, seq-01 f0 - seq-02 f0 {other_seq * 1000:.1f} mm "
          f"({inverted * 1000:.0f} mm with inverted poses)")
    assert same_seq < 0.02 and other_seq < 0.05 and inverted > 3 * other_seq
    prepare(conv, tmp_path, PrepareConfig(), progress=False)
    assert len(read_samples(tmp_path)) == 4
    assert_valid(tmp_path)


def test_real_rgbdv2_frames_fuse_at_depth_over_10000(realdata, tmp_path):
    conv = CONVERTERS.get("rgbdv2")(realdata / "rgbd_scenes_v2")
    refs = conv.frame_refs("scene_01", "scene_01")
    assert [r.frame for r in refs] == [0, 50, 100] and conv.split_of("scene_01", "scene_01") == "train"
    frames = [conv.load_frame(r) for r in refs]
    np.testing.assert_allclose(frames[0].T_world_cam, np.eye(4), atol=1e-9)
    clouds = [world_cloud(f) for f in frames]
    nn = [median_nn(clouds[a], clouds[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    ten_x = []  # the same frames read at / 1000: ten times farther
    for f in frames:
        f.depth_m = f.depth_m * 10
        ten_x.append(world_cloud(f))
    nn_1000 = [median_nn(ten_x[a], ten_x[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    print("RGB-D v2 scene_01 median NN (mm), frames 0-50, 50-100, 0-100: /10000 %s, /1000 %s" % ([round(x * 1000, 1) for x in nn], [round(x * 1000) for x in nn_1000]))
    assert max(nn) < 0.03 and min(nn_1000) > 0.2
    prepare(conv, tmp_path, PrepareConfig(), progress=False)
    assert len(read_samples(tmp_path)) == 3
    assert_valid(tmp_path)


# --- media encodings -------------------------------------------------------------------------------------


def test_source_encoding_stores_the_raw_files_where_they_are_exact(raw7, out7, rawtum, tmp_path):
    import pyarrow.parquet as pq

    from i2pbench.reader import find_parts

    def stored(root):
        table = pq.read_table(find_parts(root), columns=["sample_id", "image", "depth", "source"])
        return {sid: (img, dep, json.loads(src)["raw_files"]) for sid, img, dep, src in zip(*(table[c].to_pylist() for c in table.column_names))}

    prepare(CONVERTERS.get("7scenes")(raw7), tmp_path / "7s", PrepareConfig(image_encoding="source", depth_encoding="source", **FAST), progress=False)
    for sid, (image, depth, files) in stored(tmp_path / "7s").items():
        assert image == (raw7 / files["image"]).read_bytes()  # the colour file as is
        assert depth[:4] == b"\x89PNG" and depth != (raw7 / files["depth"]).read_bytes()  # registered depth: a new PNG
    for a, b in zip(read_samples(out7), read_samples(tmp_path / "7s")):  # the same samples as the default encodings
        np.testing.assert_array_equal(a.image, b.image)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.points, b.points)
    prepare(CONVERTERS.get("tum")(rawtum), tmp_path / "tum", PrepareConfig(image_encoding="source", depth_encoding="source", fragment_frames=6), progress=False)
    for sid, (image, depth, files) in stored(tmp_path / "tum").items():  # fr3 has no distortion: both files as they are
        assert image == (rawtum / files["image"]).read_bytes() and depth == (rawtum / files["depth"]).read_bytes()
    assert_valid(tmp_path / "tum")
