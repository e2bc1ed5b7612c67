"""`i2pbench synth`: native layouts file by file, determinism, depth/pose consistency and the id oracle."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from i2pbench.config import ConfigError
from i2pbench.errors import PluginError
from i2pbench.executor import ExecutorConfig
from i2pbench.geometry import backproject, invert, make_pose, pixel_index, project, transform
from i2pbench.imageio import read_gray16, read_rgb
from i2pbench.synth import SynthConfig, read_manifest, read_oracle, synth_config_from, synthesize

SMALL = SynthConfig(lidar_azimuth_steps=900, scannet_lost_frames=1)


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    """One small synthetic folder per layout, made once for the module."""
    base = tmp_path_factory.mktemp("synth")
    frames = {"7scenes": 4, "tum": 6, "rgbdv2": 6, "scannet": 3, "kitti": 3}
    return {layout: synthesize(base / layout, layout, scenes=1, frames=n, seed=3, config=SMALL).rawdir for layout, n in frames.items()}


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def world_cloud(depth_m: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points of a depth map and their pixel (u, v)."""
    points, uv = backproject(depth_m, K)
    return transform(T_world_cam, points.astype(np.float64)), uv.astype(int)


def assert_frames_fuse(a: np.ndarray, b: np.ndarray, ids_a: np.ndarray, ids_b: np.ndarray, tol: float = 0.01) -> None:
    """Two frames' world clouds coincide where they overlap, and overlapping points carry the same id."""
    dist, nearest = cKDTree(a).query(b)
    close = dist < 0.05
    assert close.mean() > 0.3, "the two frames barely overlap"
    assert np.median(dist[close]) < tol
    assert (ids_a[nearest[close]] == ids_b[close]).mean() > 0.97


# --- config, folder policy, determinism ----------------------------------------------------------


def test_config_rejects_unknown_and_invalid_keys():
    with pytest.raises(ConfigError, match="room_sise"):
        synth_config_from({"room_sise": [3, 3, 3]})
    with pytest.raises(ConfigError, match="objects_min <= objects_max"):
        synth_config_from({"objects_min": 5, "objects_max": 2})
    assert synth_config_from({"objects_max": 20}).objects_max == 20


def test_refuses_to_replace_a_folder_it_did_not_make(tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not made by"):
        synthesize(foreign, "7scenes", 1, 2, overwrite=True)
    with pytest.raises(ConfigError, match="not empty"):
        synthesize(foreign, "7scenes", 1, 2)
    assert (foreign / "notes.txt").read_text() == "keep me"
    with pytest.raises(PluginError, match="unknown synthetic layout"):
        synthesize(tmp_path / "x", "nyu", 1, 2)


def test_same_seed_same_bytes_other_seed_differs(tmp_path, raw):
    again = synthesize(tmp_path / "again", "7scenes", scenes=1, frames=4, seed=3, config=SMALL).rawdir
    first, second = tree_digest(raw["7scenes"]), tree_digest(again)
    assert first == second
    other = synthesize(tmp_path / "other", "7scenes", scenes=1, frames=4, seed=4, config=SMALL).rawdir
    digest = tree_digest(other)
    assert digest.keys() == first.keys()
    assert digest["room01/seq-01/frame-000000.color.png"] != first["room01/seq-01/frame-000000.color.png"]


def test_worker_processes_do_not_change_the_output(tmp_path):
    one = synthesize(tmp_path / "one", "tum", scenes=2, frames=2, seed=1, config=SMALL).rawdir
    two = synthesize(tmp_path / "two", "tum", scenes=2, frames=2, seed=1, config=SMALL, executor=ExecutorConfig("process", 2)).rawdir
    assert tree_digest(one) == tree_digest(two)


# --- 7-Scenes ------------------------------------------------------------------------------------


def test_7scenes_layout(raw):
    root = raw["7scenes"]
    names = {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file() and "oracle" not in p.parts}
    frames = {f"room01/seq-{s:02d}/frame-{i:06d}.{kind}" for s in (1, 2) for i in range(4) for kind in ("color.png", "depth.png", "pose.txt")}
    assert names == frames | {"room01/TrainSplit.txt", "room01/TestSplit.txt", "synth.json"}
    assert (root / "room01/TestSplit.txt").read_bytes() == b"sequence1\r\n"
    assert (root / "room01/TrainSplit.txt").read_bytes() == b"sequence2\r\n"
    pose = (root / "room01/seq-01/frame-000002.pose.txt").read_bytes().decode()
    number = r" {1,2}-?\d\.\d{7}e[+-]\d{3}"
    assert re.fullmatch(rf"(({number}\t){{4}}\r\n){{4}}", pose), pose
    T = np.loadtxt(root / "room01/seq-01/frame-000002.pose.txt")
    assert np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
    colour = read_rgb(root / "room01/seq-01/frame-000000.color.png")
    depth = read_gray16(root / "room01/seq-01/frame-000000.depth.png")
    assert colour.shape == (480, 640, 3) and depth.shape == (480, 640) and depth.dtype == np.uint16
    # invalid as in the real frames: 0 in the right 8 columns and in shadows at depth jumps, 65535 no return
    assert (depth[:, -8:] == 0).all() and (depth[:, :-8] == 0).mean() > 0.001
    valid = depth[(depth > 0) & (depth < 65535)]
    assert 500 < np.median(valid) < 6500 and valid.max() <= SMALL.depth_max_m * 1000


def _7scenes_frame(root: Path, seq: int, i: int):
    base = root / f"room01/seq-{seq:02d}/frame-{i:06d}"
    depth = read_gray16(f"{base}.depth.png").astype(np.float64)
    depth[depth == 65535] = 0  # 0 and 65535 are both invalid
    Kd = np.array([[585.0, 0, 320], [0, 585.0, 240], [0, 0, 1]])
    points, uv = world_cloud(depth / 1000, Kd, np.loadtxt(f"{base}.pose.txt"))
    return points, read_oracle(f"{base}.depth.png")[uv[:, 1], uv[:, 0]], base


def test_7scenes_depth_and_poses_fuse_across_frames_and_sequences(raw):
    a, ids_a, _ = _7scenes_frame(raw["7scenes"], 1, 0)
    b, ids_b, _ = _7scenes_frame(raw["7scenes"], 1, 3)
    assert_frames_fuse(a, b, ids_a, ids_b)
    # the world points of seq-01 lie on the same surfaces as the other sequence's (shared world frame)
    c, _, _ = _7scenes_frame(raw["7scenes"], 2, 0)
    ids_world = read_manifest(raw["7scenes"])["scenes"][0]["objects"]
    assert {o["id"] for o in ids_world} >= set(np.unique(ids_a).tolist())
    lo = np.min([o["bounds_min"] for o in ids_world], axis=0)
    hi = np.max([o["bounds_max"] for o in ids_world], axis=0)
    assert ((c >= lo - 0.01) & (c <= hi + 0.01)).all()


def test_7scenes_depth_is_unregistered_with_its_own_intrinsics(raw):
    """Depth pixels re-projected from f=585 into the f=525 colour camera land on the same object ids;
    reading the colour oracle at the depth pixel's own coordinates agrees much less."""
    root = raw["7scenes"]
    base = root / "room01/seq-01/frame-000001"
    depth = read_gray16(f"{base}.depth.png").astype(np.float64)
    depth[depth == 65535] = 0
    points, uv = backproject(depth / 1000, np.array([[585.0, 0, 320], [0, 585.0, 240], [0, 0, 1]]))
    ids_depth = read_oracle(f"{base}.depth.png")[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    ids_colour = read_oracle(f"{base}.color.png")
    col, row, inside = pixel_index(project(points, np.array([[525.0, 0, 320], [0, 525.0, 240], [0, 0, 1]]))[0], 640, 480)
    registered = (ids_colour[row[inside], col[inside]] == ids_depth[inside]).mean()
    same_pixel = (ids_colour[uv[:, 1].astype(int), uv[:, 0].astype(int)] == ids_depth).mean()
    assert registered > 0.99 and same_pixel < registered - 0.02


# --- TUM -----------------------------------------------------------------------------------------


def _tum_list(path: Path) -> list[tuple[float, str]]:
    lines = path.read_text().splitlines()
    assert [line.startswith("#") for line in lines[:4]] == [True, True, True, False]
    return [(float(ts), name) for ts, name in (line.split() for line in lines[3:])]


def test_tum_layout_timestamps_and_groundtruth(raw):
    root = raw["tum"] / "rgbd_dataset_freiburg1_synth_room01"
    rgb, depth = _tum_list(root / "rgb.txt"), _tum_list(root / "depth.txt")
    assert len(rgb) == len(depth) == 6
    for ts, name in rgb + depth:
        assert re.fullmatch(r"(rgb|depth)/\d{10}\.\d{6}\.png", name) and (root / name).is_file()
        assert abs(float(Path(name).stem) - ts) < 1e-9
    offsets = np.array([d - r for (r, _), (d, _) in zip(rgb, depth)])
    assert (np.abs(offsets) < 0.02).all() and np.abs(offsets).max() > 0.001
    gt = np.loadtxt(root / "groundtruth.txt")
    assert (root / "groundtruth.txt").read_text().splitlines()[2] == "# timestamp tx ty tz qx qy qz qw"
    assert gt[0, 0] < rgb[0][0] - 1.0 and gt[-1, 0] > rgb[-1][0]
    assert 95 < 1 / np.median(np.diff(gt[:, 0])) < 105
    assert np.allclose(np.linalg.norm(gt[:, 4:], axis=1), 1, atol=2e-4)
    image = read_gray16(root / depth[0][1])
    assert image.dtype == np.uint16 and (image == 0).any() and 2500 < np.median(image[image > 0]) < 32500


def test_tum_depth_fuses_with_nearest_groundtruth(raw):
    root = raw["tum"] / "rgbd_dataset_freiburg1_synth_room01"
    rgb, depth = _tum_list(root / "rgb.txt"), _tum_list(root / "depth.txt")
    gt = np.loadtxt(root / "groundtruth.txt")
    K = np.array([[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]])  # fr1, from the folder name
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)[:, None]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    fr1_distortion = np.array([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
    rays = np.c_[cv2.undistortPoints(pixels, K, fr1_distortion, criteria=criteria)[:, 0], np.ones(len(pixels))]

    def frame(k, distortion=True):
        row = gt[np.argmin(np.abs(gt[:, 0] - rgb[k][0]))]
        T = make_pose(Rotation.from_quat(row[4:]).as_matrix(), row[1:4])  # scalar last
        z = (read_gray16(root / depth[k][1]) / 5000.0).ravel()
        if not distortion:
            points, uv = world_cloud(z.reshape(480, 640), K, T)
            return points, read_oracle(root / rgb[k][1])[uv[:, 1], uv[:, 0]]
        valid = z > 0
        points = transform(T, rays[valid] * z[valid, None])
        return points, read_oracle(root / rgb[k][1]).ravel()[valid]

    (a, ids_a), (b, ids_b) = frame(0), frame(4)
    assert_frames_fuse(a, b, ids_a, ids_b, tol=0.015)  # gt is sampled at 100 Hz, not at the image time
    # the images are distorted like real fr1: ignoring the distortion fuses visibly worse
    (a, _), (b, _) = frame(0, False), frame(4, False)
    dist = cKDTree(a).query(b)[0]
    assert np.median(dist[dist < 0.05]) > 1.5 * np.median(cKDTree(frame(0)[0]).query(frame(4)[0])[0])


# --- RGB-D Scenes v2 -----------------------------------------------------------------------------


def test_rgbdv2_layout_pose_convention_and_scene_cloud(raw):
    import open3d as o3d

    root = raw["rgbdv2"]
    files = sorted(p.name for p in (root / "imgs/scene_01").iterdir())
    assert files == sorted(f"{i:05d}-{k}.png" for i in range(6) for k in ("color", "depth"))
    lines = (root / "pc/01.pose").read_text().splitlines()
    assert len(lines) == 6 and all(line.endswith(" ") for line in lines)
    poses = np.array([[float(v) for v in line.split()] for line in lines])
    assert np.allclose(poses[0], [1, 0, 0, 0, 0, 0, 0])
    K = np.array([[570.3, 0, 320], [0, 570.3, 240], [0, 0, 1]])

    def frame(k):
        qw, qx, qy, qz, *t = poses[k]  # scalar first
        T = make_pose(Rotation.from_quat([qx, qy, qz, qw]).as_matrix(), t)
        points, uv = world_cloud(read_gray16(root / f"imgs/scene_01/{k:05d}-depth.png") / 10000.0, K, T)
        return points, read_oracle(root / f"imgs/scene_01/{k:05d}-color.png")[uv[:, 1], uv[:, 0]], T

    (a, ids_a, _), (b, ids_b, T5) = frame(0), frame(5)
    assert_frames_fuse(a, b, ids_a, ids_b)
    cloud = o3d.t.io.read_point_cloud(str(root / "pc/01.ply"))
    points, colours = cloud.point.positions.numpy(), cloud.point.colors.numpy()
    ids = read_oracle(root / "pc/01.ply")
    assert len(ids) == len(points) > 10000 and colours.dtype == np.uint8
    # the scene cloud, seen from frame 5, lands on pixels of its own colour and id at the stored depth
    uv, z = project(transform(invert(T5), points.astype(np.float64)), K)
    col, row, inside = pixel_index(uv, 640, 480)
    depth5 = read_gray16(root / "imgs/scene_01/00005-depth.png")[row[inside], col[inside]] / 10000.0
    on_surface = np.abs(depth5 - z[inside]) < 0.02
    assert on_surface.mean() > 0.8
    ids5 = read_oracle(root / "imgs/scene_01/00005-color.png")[row[inside], col[inside]]
    assert (ids5[on_surface] == ids[inside][on_surface]).mean() > 0.97
    image = read_rgb(root / "imgs/scene_01/00005-color.png")[row[inside], col[inside]].astype(int)
    assert np.median(np.abs(image[on_surface] - colours[inside][on_surface])) <= 12


# --- ScanNet -------------------------------------------------------------------------------------


def test_scannet_export_layout_and_lost_poses(raw):
    root = raw["scannet"] / "scene0000_00"
    for sub, ext in (("color", "jpg"), ("depth", "png"), ("pose", "txt")):
        assert sorted(p.name for p in (root / sub).iterdir()) == sorted(f"{i}.{ext}" for i in range(3))
    assert sorted(p.name for p in (root / "intrinsic").iterdir()) == [
        "extrinsic_color.txt", "extrinsic_depth.txt", "intrinsic_color.txt", "intrinsic_depth.txt"]
    assert read_rgb(root / "color/0.jpg").shape == (968, 1296, 3)
    assert read_gray16(root / "depth/0.png").shape == (480, 640)
    assert np.loadtxt(root / "intrinsic/intrinsic_color.txt").shape == (4, 4)
    lost = [i for i in range(3) if not np.isfinite(np.loadtxt(root / f"pose/{i}.txt")).any()]
    manifest = read_manifest(raw["scannet"])["scenes"][0]
    assert lost == manifest["lost_frames"] and len(lost) == 1 and 0 not in lost
    assert "-inf" in (root / f"pose/{lost[0]}.txt").read_text()


def test_scannet_depth_fuses_and_registers_into_colour(raw):
    root = raw["scannet"] / "scene0000_00"
    Kd = np.loadtxt(root / "intrinsic/intrinsic_depth.txt")[:3, :3]
    Kc = np.loadtxt(root / "intrinsic/intrinsic_color.txt")[:3, :3]
    good = [i for i in range(3) if np.isfinite(np.loadtxt(root / f"pose/{i}.txt")).all()]
    clouds = []
    for i in good:
        T = np.loadtxt(root / f"pose/{i}.txt")
        points, uv = world_cloud(read_gray16(root / f"depth/{i}.png") / 1000.0, Kd, T)
        clouds.append((points, read_oracle(root / f"depth/{i}.png")[uv[:, 1], uv[:, 0]], T))
    assert_frames_fuse(clouds[0][0], clouds[1][0], clouds[0][1], clouds[1][1])
    points, ids, T = clouds[0]
    col, row, inside = pixel_index(project(transform(invert(T), points), Kc)[0], 1296, 968)
    colour_ids = read_oracle(root / f"color/{good[0]}.jpg")
    assert inside.mean() > 0.95 and (colour_ids[row[inside], col[inside]] == ids[inside]).mean() > 0.98


# --- KITTI ---------------------------------------------------------------------------------------


def _calib(path: Path) -> dict[str, np.ndarray]:
    return {key: np.array(values.split(), float).reshape(3, 4) for key, values in (line.split(":", 1) for line in path.read_text().splitlines())}


def test_kitti_layout_and_calibration(raw):
    root = raw["kitti"]
    seq = root / "sequences/00"
    for folder, ext in (("image_2", "png"), ("image_3", "png"), ("velodyne", "bin")):
        assert sorted(p.name for p in (seq / folder).iterdir()) == [f"{i:06d}.{ext}" for i in range(3)]
    assert read_rgb(seq / "image_2/000000.png").shape == (376, 1241, 3)
    calib = _calib(seq / "calib.txt")
    assert list(calib) == ["P0", "P1", "P2", "P3", "Tr"]
    assert all(np.allclose(calib[k][:, :3], calib["P0"][:, :3]) for k in ("P1", "P2", "P3"))
    assert calib["P2"][0, 3] > 0 > calib["P3"][0, 3] and np.allclose(calib["P0"][:, 3], 0)
    times = np.loadtxt(seq / "times.txt")
    assert times[0] == 0 and np.allclose(np.diff(times), 0.10365, atol=0.002)
    poses = np.loadtxt(root / "poses/00.txt")
    assert poses.shape == (3, 12) and np.allclose(poses[0], np.eye(4)[:3].ravel(), atol=1e-6)
    forward = np.diff(poses[:, 11])  # cam0 z (forward) of frame i in frame 0's camera: ~1 m a frame
    assert np.allclose(forward, 1.0, atol=0.05)
    scan = np.fromfile(seq / "velodyne/000000.bin", np.float32).reshape(-1, 4)
    assert len(scan) == len(read_oracle(seq / "velodyne/000000.bin")) > 20000
    assert (scan[:, 3] >= 0).all() and (scan[:, 3] < 1).all()
    elevation = np.degrees(np.arctan2(scan[:, 2], np.linalg.norm(scan[:, :2], axis=1)))
    assert -25.0 < elevation.min() < -24.0 and 1.5 < elevation.max() < 2.1
    road = scan[read_oracle(seq / "velodyne/000000.bin") == 1]  # id 1 = road: z up, sensor 1.73 m high
    assert abs(np.median(road[:, 2]) + 1.73) < 0.05


def test_kitti_lidar_projects_onto_its_objects_and_fuses_with_poses(raw):
    seq = raw["kitti"] / "sequences/00"
    calib = _calib(seq / "calib.txt")
    Tr = np.vstack([calib["Tr"], [0, 0, 0, 1]])
    scans = [np.fromfile(seq / f"velodyne/{i:06d}.bin", np.float32).reshape(-1, 4)[:, :3].astype(np.float64) for i in range(2)]
    for cam, P in ((2, calib["P2"]), (3, calib["P3"])):
        uvw = np.c_[scans[1], np.ones(len(scans[1]))] @ (P @ Tr).T
        front = uvw[:, 2] > 0
        col, row, inside = pixel_index(uvw[front, :2] / uvw[front, 2:], 1241, 376)
        image_ids = read_oracle(seq / f"image_{cam}/000001.png")[row[inside], col[inside]]
        lidar_ids = read_oracle(seq / "velodyne/000001.bin")[front][inside]
        assert inside.sum() > 5000 and (image_ids == lidar_ids).mean() > 0.95
    # compact objects (cars, poles, trees) of scan 1 fall onto the same objects of scan 0 only with the poses
    kinds = {o["id"]: o["kind"] for o in read_manifest(raw["kitti"])["scenes"][0]["objects"]}
    ids = [read_oracle(seq / f"velodyne/{i:06d}.bin") for i in (0, 1)]
    compact = [np.isin(k, [i for i, kind in kinds.items() if kind in ("car", "pole", "tree")]) for k in ids]
    poses = [np.vstack([p.reshape(3, 4), [0, 0, 0, 1]]) for p in np.loadtxt(raw["kitti"] / "poses/00.txt")]
    fused = [transform(poses[i] @ Tr, scans[i])[compact[i]] for i in (0, 1)]
    with_poses = np.median(cKDTree(fused[0]).query(fused[1])[0])
    without = np.median(cKDTree(scans[0][compact[0]]).query(scans[1][compact[1]])[0])
    assert compact[1].sum() > 200 and with_poses < 0.1 and with_poses < without / 3
