"""The converters on hostile raw data: one test per defect of the "real and broken raw data" issue, each
on synthetic raw data built here (indoor fixtures, `i2pbench synth`), each checking a value the defect
got wrong."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits
from typer.testing import CliRunner

import indoor_fixtures as fx
from i2pbench import geometry, synth
from i2pbench.cli import app
from i2pbench.convert import CONVERTERS, ConversionError, PrepareConfig
from i2pbench.convert.overlap import overlap
from i2pbench.convert.pipeline import prepare
from i2pbench.datasets.kitti import raw as kraw
from i2pbench.reader import read_samples
from i2pbench.store import read_manifest
from i2pbench.synth.config import SynthConfig
from i2pbench.validate import validate_data

FAST = PrepareConfig(fragment_frames=4)
KITTI = PrepareConfig(voxel=0.1, min_overlap=0.05)


def linked_copy(src: Path, dst: Path) -> Path:
    """A copy of a raw tree made of hard links (replace a file by unlinking it first)."""
    shutil.copytree(src, dst, copy_function=os.link)
    return dst


def replace(path: Path, data: bytes) -> None:
    path.unlink()
    path.write_bytes(data)


def skipped(out: Path, dataset: str) -> dict[str, str]:
    """`scene:sequence/frame` -> skip reason, from the manifest."""
    manifest = read_manifest(out / dataset)
    return {f"{scene}:{e['frame']}": e["reason"] for scene, entry in manifest["scenes"].items() for e in entry["skipped_frames"]}


@pytest.fixture(scope="module")
def scannet_raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("scannet") / "raw"
    with threadpool_limits(1):
        synth.synthesize(root, "scannet", scenes=1, frames=3, seed=3, config=SynthConfig(scannet_lost_frames=0))
    return root


@pytest.fixture(scope="module")
def kitti_synth(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("kitti") / "raw"
    with threadpool_limits(1):
        synth.synthesize(root, "kitti", scenes=1, frames=7, seed=5)
    return root


# --- ScanNet ----------------------------------------------------------------------------------------


def test_scannet_intrinsics_follow_the_colour_image_actually_read(scannet_raw, tmp_path):
    """An export whose colour is already 640x480 keeps the 1296x968 camera's `intrinsic_color`: K is
    scaled to the image read (before: fx 1170 on a 640x480 image, depth registered with it)."""
    small = linked_copy(scannet_raw, tmp_path / "small")
    for jpg in (small / "scene0000_00" / "color").glob("*.jpg"):
        image = cv2.imread(str(jpg))
        ok, data = cv2.imencode(".jpg", cv2.resize(image, (640, 480), interpolation=cv2.INTER_AREA), [cv2.IMWRITE_JPEG_QUALITY, 95])
        replace(jpg, data.tobytes())
    config = PrepareConfig(fragment_frames=3, voxel=0.03, min_overlap=0.1)
    prepare(CONVERTERS.get("scannet")(scannet_raw), tmp_path / "native", config, progress=False)
    prepare(CONVERTERS.get("scannet")(small), tmp_path / "small-out", config, progress=False)
    native, resized = read_samples(tmp_path / "native"), read_samples(tmp_path / "small-out")
    K_expected = geometry.resize_intrinsics(np.loadtxt(scannet_raw / "scene0000_00" / "intrinsic" / "intrinsic_color.txt")[:3, :3], 640 / 1296, 480 / 968)
    assert len(native) == len(resized) == 3
    for a, b in zip(native, resized):
        np.testing.assert_allclose(b.intrinsics, K_expected, atol=1e-9)  # fx 577.9, not 1170.2
        np.testing.assert_allclose(a.intrinsics, K_expected, atol=1e-9)
        both = (a.depth > 0) & (b.depth > 0)
        assert both.mean() > 0.8 and np.abs(a.depth_m[both] - b.depth_m[both]).max() < 1e-3  # the same registered depth
        assert b.source["resize"]["from"] == [640, 480] and a.source["resize"]["from"] == [1296, 968]
        np.testing.assert_allclose(b.source["resize"]["K_source"], K_expected, atol=1e-9)
    assert validate_data(tmp_path / "small-out").ok


def test_scannet_refuses_a_principal_point_outside_the_image(scannet_raw, tmp_path):
    raw = linked_copy(scannet_raw, tmp_path / "raw")
    path = raw / "scene0000_00" / "intrinsic" / "intrinsic_color.txt"
    K = np.loadtxt(path)
    K[0, 2] = 5000.0
    path.unlink()
    np.savetxt(path, K, fmt="%f")
    with pytest.raises(ConversionError, match=r"intrinsic_color.txt: principal point \(.*\) lies outside the 1296x968 colour image"):
        prepare(CONVERTERS.get("scannet")(raw), tmp_path / "out", PrepareConfig(pairing="single", voxel=0.05), progress=False)


def test_scannet_checks_depth_and_colour_sizes(scannet_raw, tmp_path):
    raw = linked_copy(scannet_raw, tmp_path / "raw")
    scene = raw / "scene0000_00"
    replace(scene / "depth" / "1.png", cv2.imencode(".png", np.full((100, 100), 1500, np.uint16))[1].tobytes())
    replace(scene / "color" / "2.jpg", cv2.imencode(".jpg", np.zeros((640, 640, 3), np.uint8))[1].tobytes())
    prepare(CONVERTERS.get("scannet")(raw), tmp_path / "out", PrepareConfig(pairing="single", voxel=0.05), progress=False)
    assert skipped(tmp_path / "out", "scannet") == {"scene0000_00:export/1": "depth_size", "scene0000_00:export/2": "image_size"}
    entry = read_manifest(tmp_path / "out" / "scannet")["scenes"]["scene0000_00"]["skipped_frames"]
    assert "depth is 100x100, its intrinsics are for 640x480" in entry[0]["detail"] and entry[0]["path"].endswith("depth/1.png")
    assert [s.frame for s in read_samples(tmp_path / "out")] == [0]


def test_scannet_names_the_missing_export_folders(scannet_raw, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(scannet_raw / "scene0000_00" / "color", raw / "scene0000_00" / "color")
    shutil.copytree(scannet_raw / "scene0000_00" / "intrinsic", raw / "scene0000_00" / "intrinsic")
    with pytest.raises(ConversionError, match=r"no scannet scenes found; expected .*color/ depth/ pose/ intrinsic/.*\n  left out .*scene0000_00: an incomplete export: no depth/ pose/"):
        prepare(CONVERTERS.get("scannet")(raw), tmp_path / "out", PrepareConfig(), progress=False)


# --- KITTI ------------------------------------------------------------------------------------------


def kitti_pose_lines(raw: Path) -> list[str]:
    return (raw / "poses" / "00.txt").read_text().splitlines()


def test_kitti_poses_and_scans_go_through_the_frame_checks(kitti_synth, tmp_path):
    """A non-rigid pose line, a NaN pose line and a missing scan are skipped with their reasons (before:
    used as is, `empty_fragment`, and dropped uncounted); their neighbours leave those scans out."""
    raw = linked_copy(kitti_synth, tmp_path / "raw")
    lines = kitti_pose_lines(raw)
    pose = np.array(lines[2].split(), float).reshape(3, 4)
    pose[:, :3] *= 4.0  # a rotation 4x too wide: the cloud would be 4x too wide
    lines[2] = " ".join(f"{v:e}" for v in pose.ravel())
    lines[4] = " ".join(["nan"] * 12)
    replace(raw / "poses" / "00.txt", ("\n".join(lines) + "\n").encode())
    (raw / "sequences" / "00" / "velodyne" / "000005.bin").unlink()
    prepare(CONVERTERS.get("kitti")(raw, {"fuse_scans": 1}), tmp_path / "out", KITTI, progress=False)
    assert skipped(tmp_path / "out", "kitti") == {"00:image_2/2": "bad_pose", "00:image_2/4": "nonfinite_pose", "00:image_2/5": "missing_file"}
    entry = read_manifest(tmp_path / "out" / "kitti")["scenes"]["00"]
    details = {e["frame"]: e for e in entry["skipped_frames"]}
    assert details["image_2/2"]["path"].endswith("poses/00.txt") and "line 3" in details["image_2/2"]["detail"]
    assert details["image_2/5"]["path"].endswith("velodyne/000005.bin")
    samples = {s.frame: s for s in read_samples(tmp_path / "out")}
    assert sorted(samples) == [0, 1, 3, 6]
    assert samples[1].source["missing_scans"] == {"2": "bad_pose"} and samples[3].source["missing_scans"] == {"2": "bad_pose", "4": "nonfinite_pose"}
    assert samples[6].source["missing_scans"] == {"5": "missing_file"}
    with pytest.raises(ConversionError, match=r"--strict: 00/image_2 frame 2 \(.*poses/00.txt\): bad_pose"):
        prepare(CONVERTERS.get("kitti")(raw, {"fuse_scans": 1}), tmp_path / "strict", PrepareConfig(voxel=0.1, strict=True), progress=False)


def test_kitti_overlap_counts_only_the_real_image_area(kitti_synth, tmp_path):
    """Points landing on the zero padding (rows 0-51 and 428-479 of the stored 640x480) are not in view
    (before: 5-11 % of the points counted there); the kept view is the real area widened by fov_margin."""
    prepare(CONVERTERS.get("kitti")(kitti_synth, {"fuse_scans": 0, "fov_margin": 40}), tmp_path, KITTI, progress=False)
    for s in read_samples(tmp_path):
        uv, z = geometry.project(geometry.transform(s.T_cam_from_cloud, s.points.astype(np.float64)), s.intrinsics)
        on_padding = (uv[:, 1] >= -0.5) & (uv[:, 1] < 479.5) & ~((uv[:, 1] >= 51.5) & (uv[:, 1] < 427.5)) & (uv[:, 0] >= -0.5) & (uv[:, 0] < 639.5)
        assert on_padding.mean() > 0.03  # the 40 px margin puts points there
        assert s.source["visibility"]["area"] == [0, 52, 640, 428]
        whole = overlap(s.points, s.T_cam_from_cloud, s.intrinsics, 640, 480, footprint_m=s.source["visibility"]["footprint_m"])
        assert s.overlap == pytest.approx(whole - on_padding.mean(), abs=0.01) and s.overlap < whole - 0.03
        margin = 40 + 0.5
        assert (uv[:, 1] > 52 - margin).all() and (uv[:, 1] < 427 + margin).all()  # fov_margin around the real rows only
    assert validate_data(tmp_path).ok


def kitti_truth_visibility(raw: Path, sample) -> np.ndarray:
    """Per point: does the GT camera see it (its object id, from the nearest raw scan point, equals the
    id of the pixel it lands on in the rendered image's oracle)?"""
    seq = kraw.KittiSequence.open(raw, "00", "left")
    T_cloud_world = np.array(sample.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)
    cam0 = geometry.transform(geometry.invert(seq.poses[sample.frame]) @ geometry.invert(T_cloud_world), sample.points.astype(np.float64))
    scans, ids = [], []
    for j in sample.source["fused_scans"]:
        scans.append(geometry.transform(geometry.invert(seq.poses[sample.frame]) @ seq.poses[j] @ seq.calib.Tr, kraw.read_scan(seq.scan_path(j)).astype(np.float64)))
        ids.append(synth.read_oracle(seq.scan_path(j)))
    point_ids = np.concatenate(ids)[cKDTree(np.concatenate(scans)).query(cam0)[1]]
    pixel_ids = synth.read_oracle(seq.image_path(sample.frame))
    uv, z = geometry.project(geometry.transform(sample.T_cam_from_cloud, sample.points.astype(np.float64)), sample.intrinsics)
    crop = sample.source["crop_pad"]
    _, _, stored = geometry.pixel_index(uv, sample.width, sample.height)  # on the stored image...
    col, row, inside = geometry.pixel_index(uv + [crop["offset_x"], crop["offset_y"]], crop["source_width"], crop["source_height"])
    inside &= stored & (z > 0)  # ... and on a real pixel of the source
    truth = np.zeros(len(uv), bool)
    truth[inside] = pixel_ids[row[inside], col[inside]] == point_ids[inside]
    return truth


def test_kitti_fused_overlap_matches_what_the_camera_sees(kitti_synth, tmp_path):
    """With 7 scans fused, a fixed 2 px z-buffer splat let near points hide far ones (overlap ~0.6 where
    the renderer's ids say ~0.85); the voxel-footprint test agrees with the ids."""
    prepare(CONVERTERS.get("kitti")(kitti_synth, {"fuse_scans": 3}), tmp_path, PrepareConfig(voxel=0.05, min_overlap=0.05, stride=3), progress=False)
    for s in read_samples(tmp_path):
        truth = kitti_truth_visibility(kitti_synth, s)
        K, w, h = s.intrinsics.copy(), 640, 376
        K[1, 2] -= 52
        splat = geometry.overlap_ratio(s.points, s.T_cam_from_cloud, K, w, h)  # the old test, on the real area only
        assert abs(s.overlap - truth.mean()) < 0.03 and s.overlap > 0.75, (s.frame, s.overlap, truth.mean())
        assert splat < truth.mean() - 0.1, (s.frame, splat, truth.mean())


def test_kitti_without_its_camera_folder_exits_non_zero_with_a_hint_and_the_fixed_rerun_needs_no_overwrite(kitti_synth, tmp_path):
    """The failed run wrote no sample, so its options pin nothing: the rerun with the hinted `--camera right`
    writes the samples without `--overwrite` (before: refused, "prepared with other parameters")."""
    raw = linked_copy(kitti_synth, tmp_path / "raw")
    shutil.rmtree(raw / "sequences" / "00" / "image_2")
    command = ["prepare", "kitti", "--raw", str(raw), "--out", str(tmp_path / "out"), "--quiet", "--fuse-scans", "0", "--voxel", "0.2"]
    result = CliRunner().invoke(app, command)
    assert result.exit_code == 1, result.output
    assert "no samples written" in result.output and "missing_file: 7" in result.output and "use --camera right" in result.output
    ok = CliRunner().invoke(app, [*command, "--camera", "right"])
    assert ok.exit_code == 0 and "7 samples written" in ok.output, ok.output
    manifest = read_manifest(tmp_path / "out" / "kitti")
    assert manifest["scenes"]["00"]["parameters"]["options"]["camera"] == "right" and manifest["scenes"]["00"]["n_samples"] == 7
    assert "mixed_parameters" not in manifest and {s.sequence for s in read_samples(tmp_path / "out")} == {"image_3"}


def test_kitti_root_is_found_below_raw(kitti_synth, tmp_path):
    raw = tmp_path / "downloads"
    linked_copy(kitti_synth, raw / "data_odometry" / "dataset")
    converter = CONVERTERS.get("kitti")(raw)
    assert converter.discover_scenes() == ["00"]
    linked_copy(kitti_synth, raw / "second_copy")
    with pytest.raises(ConversionError, match="several KITTI roots"):
        CONVERTERS.get("kitti")(raw).discover_scenes()


# --- TUM --------------------------------------------------------------------------------------------


def test_tum_without_freiburg_in_the_name_needs_a_camera(tmp_path):
    fx.write_tum(tmp_path / "raw", "rgbd_dataset_my_office", frames=4)
    with pytest.raises(ConversionError, match=r"rgbd_dataset_my_office: the folder name names no Freiburg camera .*--camera fr1, fr2, fr3 or default"):
        prepare(CONVERTERS.get("tum")(tmp_path / "raw"), tmp_path / "out", FAST, progress=False)
    assert not (tmp_path / "out" / "tum").exists() or not list((tmp_path / "out").rglob("*.parquet"))
    prepare(CONVERTERS.get("tum")(tmp_path / "raw", {"camera": "fr3"}), tmp_path / "out", FAST, progress=False)
    for s in read_samples(tmp_path / "out"):
        np.testing.assert_allclose(s.intrinsics, fx.K_TUM_FR3)


def test_tum_ground_truth_is_interpolated_and_gaps_skip_frames(tmp_path):
    """Ground truth written half a step (5 ms) off the frames: interpolating between the bracketing poses
    recovers the frame's pose far better than the nearest pose did; a frame in a gap of the ground truth
    is skipped."""
    folder = fx.write_tum(tmp_path / "raw", frames=6)
    gt = ["# ground truth trajectory\n# file: 'synthetic.bag'\n# timestamp tx ty tz qx qy qz qw\n"]
    for k in range(-50, 60):
        t = k / 10 + 0.05  # 5 ms after the 100 Hz grid, in frame units of 0.1 s
        if abs(t - 3) < 0.35:
            continue  # a 70 ms hole around frame 3
        T = fx.pose_at(t)
        gt.append(f"{fx.TUM_T0 + 0.1 * t:.6f} " + " ".join(f"{x:.9f}" for x in (*T[:3, 3], *Rotation.from_matrix(T[:3, :3]).as_quat())) + "\n")
    replace(folder / "groundtruth.txt", "".join(gt).encode())
    summary = prepare(CONVERTERS.get("tum")(tmp_path / "raw"), tmp_path / "out", PrepareConfig(fragment_frames=6), progress=False)
    assert summary.skipped["freiburg3_room"] == {"no_depth": 1, "missing_pose": 1} and skipped(tmp_path / "out", "tum")["freiburg3_room:freiburg3_room/3"] == "missing_pose"
    for s in read_samples(tmp_path / "out"):
        T_world_cam = geometry.invert(s.T_cam_from_cloud)  # TUM clouds are in the motion-capture (world) frame
        truth, nearest = fx.pose_at(s.frame), fx.pose_at(s.frame + 0.05)
        error = np.linalg.norm(T_world_cam[:3, 3] - truth[:3, 3])
        assert error < 2e-5 and error < np.linalg.norm(nearest[:3, 3] - truth[:3, 3]) / 20, (s.frame, error)
        assert geometry.rotation_angle_deg(T_world_cam[:3, :3].T @ truth[:3, :3]) < 0.005
        lo, hi = s.source["timestamps"]["pose_timestamps"]
        assert lo <= s.source["timestamp"] <= hi and hi - lo == pytest.approx(0.01, abs=1e-6)


def test_tum_two_sequences_of_one_name_are_an_error(tmp_path):
    fx.write_tum(tmp_path / "raw" / "a", frames=2)
    fx.write_tum(tmp_path / "raw" / "b", frames=2)
    with pytest.raises(ConversionError, match=r"two TUM sequences are named 'freiburg3_room': .*a/rgbd_dataset_freiburg3_room and .*b/rgbd_dataset_freiburg3_room"):
        prepare(CONVERTERS.get("tum")(tmp_path / "raw"), tmp_path / "out", FAST, progress=False)


def test_no_scenes_describes_the_expected_layout(tmp_path):
    (tmp_path / "raw" / "something").mkdir(parents=True)
    with pytest.raises(ConversionError, match=r"no tum scenes found; expected rgbd_dataset_freiburgN_<name>/\{rgb.txt, depth.txt, groundtruth.txt"):
        prepare(CONVERTERS.get("tum")(tmp_path / "raw"), tmp_path / "out", FAST, progress=False)
    with pytest.raises(ConversionError, match=r"no 7scenes scenes found; expected <scene>/\{TrainSplit.txt, TestSplit.txt\}"):
        prepare(CONVERTERS.get("7scenes")(tmp_path / "raw"), tmp_path / "out", FAST, progress=False)


# --- frame faults -------------------------------------------------------------------------------------


def test_empty_file_symlink_loop_and_directory_are_frame_faults(raw7, tmp_path):
    """Three frame files that used to end `prepare` in a traceback are skipped and counted; `--strict`
    names the file."""
    raw = linked_copy(raw7, tmp_path / "raw")
    seq = raw / "room" / "seq-01"
    replace(seq / "frame-000001.color.png", b"")
    (seq / "frame-000002.color.png").unlink()
    os.symlink("frame-000002.color.png", seq / "frame-000002.color.png")  # points at itself: a loop
    (seq / "frame-000003.depth.png").unlink()
    (seq / "frame-000003.depth.png").mkdir()
    prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", FAST, progress=False)
    assert skipped(tmp_path / "out", "7scenes") == {"room:seq-01/1": "unreadable_image", "room:seq-01/2": "unreadable_file", "room:seq-01/3": "unreadable_file"}
    details = {e["frame"]: e["detail"] for e in read_manifest(tmp_path / "out" / "7scenes")["scenes"]["room"]["skipped_frames"]}
    assert details == {"seq-01/1": "file is empty (0 bytes)", "seq-01/2": "Too many levels of symbolic links", "seq-01/3": "is a directory, not a file"}
    assert sorted(s.sample_id for s in read_samples(tmp_path / "out")) == ["7scenes/room/seq-01/0"] + [f"7scenes/room/seq-02/{i}" for i in range(4)]
    with pytest.raises(ConversionError, match=r"--strict: room/seq-01 frame 1 \(.*frame-000001.color.png\): unreadable_image: file is empty"):
        prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "strict", PrepareConfig(fragment_frames=4, strict=True), progress=False)


# --- data dropped without a word --------------------------------------------------------------------


def test_a_scene_without_samples_is_not_prepared_and_a_rerun_writes_it(raw7, tmp_path):
    raw = linked_copy(raw7, tmp_path / "raw")
    for png in (raw / "room").rglob("*.depth.png"):
        replace(png, cv2.imencode(".png", np.full((480, 640), 65535, np.uint16))[1].tobytes())
    with pytest.raises(ConversionError, match=r"no samples written to .*7scenes:\n  room: frames skipped \(empty_fragment: 8\)"):
        prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", FAST, progress=False)
    assert read_manifest(tmp_path / "out" / "7scenes")["scenes"]["room"]["n_samples"] == 0
    shutil.rmtree(raw)
    linked_copy(raw7, raw)  # the raw data fixed
    summary = prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", FAST, progress=False)
    assert summary.reused == [] and summary.n_samples == 8  # before: "already prepared", nothing written


def test_left_out_folders_are_reported(raw7, tmp_path):
    raw = linked_copy(raw7, tmp_path / "raw")
    fx.write_7scenes(raw, "nosplit", {1: "test"}, frames=1)
    for split_file in ("TrainSplit.txt", "TestSplit.txt"):
        (raw / "nosplit" / split_file).unlink()
    (raw / "room" / "seq-03").mkdir()  # a sequence no split file lists
    (raw / "room" / "TestSplit.txt").unlink()
    (raw / "room" / "TestSplit.txt").write_bytes(b"sequence2\r\nsequence4\r\n")
    (raw / "room" / "seq-04").mkdir()  # listed, but empty
    summary = prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", FAST, progress=False)
    assert summary.ignored == {
        str(raw / "nosplit"): "has seq-XX folders of frames but neither TrainSplit.txt nor TestSplit.txt",
        str(raw / "room" / "seq-03"): "listed in none of TrainSplit.txt, TestSplit.txt",
        "room/seq-04": "the sequence has no frames",
    }
    assert summary.n_samples == 8
    result = CliRunner().invoke(app, ["prepare", "7scenes", "--raw", str(raw), "--out", str(tmp_path / "cli"), "--quiet", "--fragment-frames", "4"])
    assert result.exit_code == 0 and f"left out {raw / 'nosplit'}: has seq-XX folders of frames" in result.output and "left out room/seq-04" in result.output


def test_overwrite_some_scenes_records_each_scenes_parameters(raw7, tmp_path):
    raw = linked_copy(raw7, tmp_path / "raw")
    fx.write_7scenes(raw, "annex", {1: "train"}, frames=2)
    converter = CONVERTERS.get("7scenes")(raw)
    prepare(converter, tmp_path / "out", FAST, progress=False)
    summary = prepare(converter, tmp_path / "out", PrepareConfig(fragment_frames=4, voxel=0.03), scenes=["room"], overwrite=True, progress=False)
    manifest = read_manifest(tmp_path / "out" / "7scenes")
    assert manifest["scenes"]["room"]["parameters"]["voxel"] == 0.03 and manifest["scenes"]["annex"]["parameters"]["voxel"] == 0.015
    assert manifest["parameters"]["voxel"] == 0.03 and manifest["mixed_parameters"] == ["annex"] == summary.mixed_parameters
    assert any("['annex'] were prepared with other parameters" in w for w in validate_data(tmp_path / "out").warnings)
    with pytest.raises(ConversionError, match=r"\['annex'\] were prepared with other parameters .*'voxel': \(0.015, 0.03\)"):
        prepare(converter, tmp_path / "out", PrepareConfig(fragment_frames=4, voxel=0.03), progress=False)
    prepare(converter, tmp_path / "out", PrepareConfig(fragment_frames=4, voxel=0.03), scenes=["annex"], overwrite=True, progress=False)
    assert "mixed_parameters" not in read_manifest(tmp_path / "out" / "7scenes")


# --- names that become paths --------------------------------------------------------------------------


def test_a_raw_folder_named_dot_dot_writes_nothing(tmp_path):
    fx.write_tum(tmp_path / "raw", "rgbd_dataset_..", frames=2)
    out = tmp_path / "data"
    (out / "tum").mkdir(parents=True)
    (out / "tum" / "part-00000.parquet").write_bytes(b"someone else's file")
    with pytest.raises(ConversionError, match=r"tum scene name '\.\.' is a relative folder reference; rename its raw folder"):
        prepare(CONVERTERS.get("tum")(tmp_path / "raw", {"camera": "fr3"}), out, FAST, progress=False)
    assert (out / "tum" / "part-00000.parquet").read_bytes() == b"someone else's file"
    assert sorted(p.name for p in out.rglob("*")) == ["part-00000.parquet", "tum"]


def test_rgbd_folder_given_as_dot_is_named_after_its_folder(tmp_path, monkeypatch):
    capture = tmp_path / "desk_capture"
    K = fx.K_RGBDV2
    (capture / "color").mkdir(parents=True)
    for i in range(2):
        rgb, depth = fx.render(fx.pose_at(i), K)
        fx.write_png(capture / "color" / f"{i}.png", rgb)
        fx.write_png(capture / "depth" / f"{i}.png", np.round(depth * 1000).astype(np.uint16))
        (capture / "pose").mkdir(exist_ok=True)
        np.savetxt(capture / "pose" / f"{i}.txt", fx.pose_at(i))
    np.savetxt(capture / "K.txt", K)
    monkeypatch.chdir(capture)
    result = CliRunner().invoke(app, ["prepare", "rgbd-folder", "--raw", ".", "--out", str(tmp_path / "data"), "--quiet", "--fragment-frames", "2"])
    assert result.exit_code == 0 and "2 samples written" in result.output, result.output
    assert sorted(s.sample_id for s in read_samples(tmp_path / "data")) == ["rgbd-folder/desk_capture/rgbd/0", "rgbd-folder/desk_capture/rgbd/1"]
    shown = CliRunner().invoke(app, ["inspect", str(tmp_path / "data")])
    assert shown.exit_code == 0 and "desk_capture" in shown.output


def test_seven_scenes_pose_and_split_files_as_hostile_input_keep_their_names(raw7, tmp_path):
    """A symlink loop on a pose file is a frame fault too (`unreadable_file`), named in the manifest."""
    raw = linked_copy(raw7, tmp_path / "raw")
    pose = raw / "room" / "seq-02" / "frame-000000.pose.txt"
    pose.unlink()
    os.symlink(pose.name, pose)
    prepare(CONVERTERS.get("7scenes")(raw), tmp_path / "out", FAST, progress=False)
    entry = read_manifest(tmp_path / "out" / "7scenes")["scenes"]["room"]["skipped_frames"]
    assert [(e["frame"], e["reason"], Path(e["path"]).name) for e in entry] == [("seq-02/0", "unreadable_file", "frame-000000.pose.txt")]
