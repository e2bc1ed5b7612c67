"""ScanNet (exports and .sens), KITTI (fused LiDAR, crop/pad) and plain RGB-D folder converters.

The raw fixtures are rendered here by ray casting a few textured planes (a room for the RGB-D layouts,
a street with a spinning LiDAR for KITTI), so every GT pose can be checked against the texture: cloud
points projected by the stored pose must land on pixels of their own colour.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from i2pbench import geometry
from i2pbench.convert import ConversionError, CONVERTERS
from i2pbench.convert.config import PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.datasets.kitti import converter as kitti
from i2pbench.datasets.kitti import raw as kraw
from i2pbench.datasets.scannet import sens
from i2pbench.reader import SampleReader
from i2pbench.store import read_manifest
from gt_checks import check_projection

PALETTE = np.array([[230, 40, 40], [40, 200, 60], [50, 70, 230], [235, 220, 40], [220, 60, 220], [40, 210, 220], [245, 245, 245], [90, 60, 30]], np.uint8)
ROOM_CELL, STREET_CELL = 0.5, 2.0  # texture cell sizes in metres


# --- a tiny ray caster ----------------------------------------------------------------------------
def texture(points: np.ndarray, cell: float) -> np.ndarray:
    """Checker colour of world points: one palette entry per `cell`-sized cube."""
    cells = np.floor(points / cell).astype(np.int64)
    return PALETTE[(cells[:, 0] + 3 * cells[:, 1] + 5 * cells[:, 2]) % len(PALETTE)]


def cast(origin: np.ndarray, dirs: np.ndarray, planes: list[tuple[np.ndarray, float]], max_t: float = np.inf) -> np.ndarray:
    """Ray parameter of the nearest hit of each ray on the planes n.x = d (inf when none)."""
    best = np.full(len(dirs), np.inf)
    for n, d in planes:
        denom = dirs @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (d - origin @ n) / denom
        t[~np.isfinite(t) | (t <= 1e-6)] = np.inf
        best = np.minimum(best, t)
    best[best > max_t] = np.inf
    return best


def render(world_from_cam: np.ndarray, K: np.ndarray, width: int, height: int, planes, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Colour (RGB uint8) and z-depth (metres, 0 = nothing hit) of a pinhole camera."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1).reshape(-1, 3)
    dirs = rays @ world_from_cam[:3, :3].T
    t = cast(world_from_cam[:3, 3], dirs, planes)
    hit = np.isfinite(t)
    colour = np.zeros((len(t), 3), np.uint8)
    colour[hit] = texture(world_from_cam[:3, 3] + t[hit, None] * dirs[hit], cell)
    depth = np.where(hit, t, 0.0)  # rays have z = 1 in the camera, so t is the z-depth
    return colour.reshape(height, width, 3), depth.reshape(height, width)


ROOM = [(np.array(n, float), d) for n, d in [((0, 0, 1), 0.0), ((0, 0, 1), 3.0), ((1, 0, 0), -3.0), ((1, 0, 0), 2.5), ((0, 1, 0), -2.8), ((0, 1, 0), 3.2)]]


def room_pose(k: int) -> np.ndarray:
    """Camera-to-world of a hand-held camera at 1.4 m turning slowly in the room (z up, camera z forward)."""
    look = Rotation.from_euler("x", -90, degrees=True)  # camera z forward -> world y, camera y down -> world -z
    turn = Rotation.from_euler("z", 6 * k, degrees=True) * Rotation.from_euler("x", -10, degrees=True)
    return geometry.make_pose((turn * look).as_matrix(), [0.1 * k, 0.05 * k, 1.4])


def validate_ok(root: Path) -> None:
    validate = pytest.importorskip("i2pbench.validate")
    report = validate.validate_data(root)
    assert report.ok, report.errors[:5]


# --- ScanNet ----------------------------------------------------------------------------------------
K_COLOUR = np.array([[1170.2, 0, 647.8], [0, 1169.6, 483.2], [0, 0, 1.0]])
K_DEPTH = np.array([[577.6, 0, 318.9], [0, 577.6, 238.9], [0, 0, 1.0]])
SCANNET_FRAMES = 4
LOST = 2  # the frame whose pose is -inf (lost tracking)


def mat4(K: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = K
    return M


@pytest.fixture(scope="module")
def scannet_frames():
    """(pose, colour 1296x968, depth 640x480 uint16 mm) of the room sequence; frame LOST has a -inf pose."""
    frames = []
    for k in range(SCANNET_FRAMES):
        pose = room_pose(k)
        half, _ = render(pose, geometry.resize_intrinsics(K_COLOUR, 0.5, 0.5), 648, 484, ROOM, ROOM_CELL)
        colour = cv2.resize(half, (1296, 968), interpolation=cv2.INTER_NEAREST)  # 4x cheaper; texture cells are ~100 px
        _, depth = render(pose, K_DEPTH, 640, 480, ROOM, ROOM_CELL)
        frames.append((np.full((4, 4), -np.inf) if k == LOST else pose, colour, np.round(depth * 1000).astype(np.uint16)))
    return frames


@pytest.fixture(scope="module")
def scannet_raw(tmp_path_factory, scannet_frames) -> Path:
    """RAW/scans/scene0000_00 as a SensReader export and RAW/sens/scene0001_00/scene0001_00.sens, same frames."""
    root = tmp_path_factory.mktemp("scannet")
    frames = scannet_frames
    export = root / "export" / "scans" / "scene0000_00"
    for sub in ("color", "depth", "pose", "intrinsic"):
        (export / sub).mkdir(parents=True)
    for name, K in (("intrinsic_color", K_COLOUR), ("intrinsic_depth", K_DEPTH)):
        np.savetxt(export / "intrinsic" / f"{name}.txt", mat4(K), fmt="%f")
    for name in ("extrinsic_color", "extrinsic_depth"):
        np.savetxt(export / "intrinsic" / f"{name}.txt", np.eye(4), fmt="%f")
    for k, (pose, colour, depth) in enumerate(frames):
        cv2.imwrite(str(export / "color" / f"{k}.jpg"), cv2.cvtColor(colour, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
        cv2.imwrite(str(export / "depth" / f"{k}.png"), depth)
        np.savetxt(export / "pose" / f"{k}.txt", pose, fmt="%f")
    scene = root / "sens" / "scene0001_00"
    scene.mkdir(parents=True)
    header = sens.SensHeader(mat4(K_COLOUR), mat4(K_DEPTH), 1296, 968, 640, 480)
    assert sens.write_sens(scene / "scene0001_00.sens", header, frames) == SCANNET_FRAMES
    return root


def test_sens_round_trip(scannet_raw, scannet_frames):
    path = scannet_raw / "sens" / "scene0001_00" / "scene0001_00.sens"
    header = sens.read_sens_header(path)
    assert (header.version, header.num_frames, header.color_compression, header.depth_compression) == (4, SCANNET_FRAMES, "jpeg", "zlib_ushort")
    assert (header.color_width, header.color_height, header.depth_width, header.depth_height, header.depth_shift) == (1296, 968, 640, 480, 1000.0)
    np.testing.assert_allclose(header.intrinsic_color[:3, :3], K_COLOUR, rtol=1e-6)
    frames = scannet_frames
    streamed = list(sens.iter_sens_frames(path))
    index = sens.index_sens(path)
    assert [f.index for f in streamed] == [e.index for e in index.frames] == list(range(SCANNET_FRAMES))
    for (pose, colour, depth), frame in zip(frames, streamed):
        np.testing.assert_array_equal(frame.depth_raw(), depth)  # zlib is lossless
        assert np.abs(frame.color().astype(int) - colour).mean() < 6  # JPEG (quality 95; checker edges)
        np.testing.assert_allclose(frame.camera_to_world, pose.astype(np.float32))
    random_access = sens.read_sens_frame(index, index.frames[3])
    np.testing.assert_array_equal(random_access.depth_raw(), frames[3][2])
    assert np.isneginf(index.frames[LOST].camera_to_world).all()


@pytest.mark.parametrize("layout", ["export", "sens"])
def test_scannet_prepare(scannet_raw, tmp_path, layout):
    config = PrepareConfig(fragment_frames=3, voxel=0.03, min_overlap=0.1)
    converter = CONVERTERS.get("scannet")(scannet_raw / layout)
    summary = prepare(converter, tmp_path, config, progress=False)
    scene = converter.discover_scenes()[0]
    assert converter.scene_sequences(scene) == [layout]
    manifest = read_manifest(tmp_path / "scannet")["scenes"][scene]
    assert manifest["skipped"] == {"lost_tracking": 1}
    assert manifest["skipped_frames"][0]["frame"] == f"{layout}/{LOST}"
    samples = list(SampleReader(tmp_path))
    assert summary.n_samples == len(samples) == SCANNET_FRAMES - 1
    assert {s.split for s in samples} == {"test"}
    K_expected = geometry.resize_intrinsics(K_COLOUR, 640 / 1296, 480 / 968)
    for sample in samples:
        assert sample.image.shape == (480, 640, 3)
        np.testing.assert_allclose(sample.intrinsics, K_expected, atol=1e-4)  # float32 in .sens
        pose = room_pose(sample.frame)
        _, truth = render(pose, K_expected, 640, 480, ROOM, ROOM_CELL)
        stored = sample.depth_m
        both = (stored > 0) & (truth > 0)
        assert both.mean() > 0.9  # registered depth covers the colour grid
        assert np.median(np.abs(stored[both] - truth[both])) < 0.01
        check_projection(sample)
    validate_ok(tmp_path)


def test_scannet_export_and_sens_agree(scannet_raw, tmp_path):
    config = PrepareConfig(pairing="single", voxel=0.05)
    for layout in ("export", "sens"):
        prepare(CONVERTERS.get("scannet")(scannet_raw / layout), tmp_path / layout, config, progress=False)
    a = {s.frame: s for s in SampleReader(tmp_path / "export")}
    b = {s.frame: s for s in SampleReader(tmp_path / "sens")}
    assert sorted(a) == sorted(b) == [k for k in range(SCANNET_FRAMES) if k != LOST]
    for k in a:
        np.testing.assert_array_equal(a[k].depth, b[k].depth)
        assert abs(len(a[k].points) - len(b[k].points)) < 0.02 * len(a[k].points)


def test_scannet_split_file(scannet_raw, tmp_path):
    (tmp_path / "scannetv2_val.txt").write_text("scene0000_00\n")
    converter = CONVERTERS.get("scannet")(scannet_raw / "export", {"split_dir": str(tmp_path)})
    assert converter.split_of("scene0000_00", "export") == "val"
    assert CONVERTERS.get("scannet")(scannet_raw / "export").split_of("scene0000_00", "export") == "test"


def test_truncated_sens(scannet_raw, tmp_path):
    source = scannet_raw / "sens" / "scene0001_00" / "scene0001_00.sens"
    index = sens.index_sens(source)
    raw = tmp_path / "raw" / "scene0002_00"
    raw.mkdir(parents=True)
    cut = index.frames[3].offset + 1000  # inside frame 3's colour
    (raw / "scene0002_00.sens").write_bytes(source.read_bytes()[:cut])
    truncated = sens.index_sens(raw / "scene0002_00.sens")
    assert len(truncated.frames) == 3 and "frame 3 of 4" in truncated.error
    with pytest.raises(sens.SensFormatError, match="frame 3 of 4"):
        list(sens.iter_sens_frames(raw / "scene0002_00.sens"))
    config = PrepareConfig(pairing="single", voxel=0.05)
    with pytest.raises(ConversionError, match="truncated_file.*frame 3"):
        prepare(CONVERTERS.get("scannet")(tmp_path / "raw"), tmp_path / "strict", PrepareConfig(pairing="single", strict=True), progress=False)
    assert not list((tmp_path / "strict").rglob("*.parquet"))
    prepare(CONVERTERS.get("scannet")(tmp_path / "raw"), tmp_path / "out", config, progress=False)
    manifest = read_manifest(tmp_path / "out" / "scannet")["scenes"]["scene0002_00"]
    assert manifest["skipped"] == {"lost_tracking": 1, "truncated_file": 1}
    assert manifest["n_samples"] == 2  # frames 0 and 1 (2 lost tracking, 3 cut off)


# --- KITTI ------------------------------------------------------------------------------------------
# Sequence 00's published calibration (rectified projections and velodyne -> cam0).
P_KITTI = {
    "P0": [718.856, 0, 607.1928, 0, 0, 718.856, 185.2157, 0, 0, 0, 1, 0],
    "P1": [718.856, 0, 607.1928, -386.1448, 0, 718.856, 185.2157, 0, 0, 0, 1, 0],
    "P2": [718.856, 0, 607.1928, 45.38225, 0, 718.856, 185.2157, -0.1130887, 0, 0, 1, 0.003779761],
    "P3": [718.856, 0, 607.1928, -337.2877, 0, 718.856, 185.2157, 2.369057, 0, 0, 1, 0.004915215],
    "Tr": [4.276802e-04, -9.999672e-01, -8.084492e-03, -1.198460e-02, -7.210626e-03, 8.081198e-03, -9.999413e-01,
           -5.403985e-02, 9.999739e-01, 4.859486e-04, -7.206934e-03, -2.921969e-01],
}
KITTI_SIZE = (1241, 376)
KITTI_FRAMES = 5
STREET = [(np.array(n, float), d) for n, d in [((0, 1, 0), 1.65), ((1, 0, 0), -6.0), ((1, 0, 0), 7.0), ((0, 0, 1), 45.0)]]


def street_pose(i: int) -> np.ndarray:
    """cam0 of frame i -> world (cam0 of frame 0): driving forward ~0.9 m a frame, turning slightly."""
    return geometry.make_pose(Rotation.from_euler("y", 0.8 * i, degrees=True).as_matrix(), [0.03 * i, 0.0, 0.9 * i])


def lidar_scan(world_from_velo: np.ndarray) -> np.ndarray:
    """An HDL-64-like scan (64 beams, -24.8..+2 degrees) of the street, velodyne frame, with reflectance."""
    elevation, azimuth = np.meshgrid(np.radians(np.linspace(-24.8, 2.0, 64)), np.radians(np.arange(0, 360, 0.5)))
    dirs = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], -1).reshape(-1, 3)
    t = cast(world_from_velo[:3, 3], dirs @ world_from_velo[:3, :3].T, STREET, max_t=80.0)
    hit = np.isfinite(t)
    points = dirs[hit] * t[hit, None]
    return np.hstack([points, np.full((len(points), 1), 0.4)]).astype("<f4")


@pytest.fixture(scope="module")
def kitti_raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("kitti")
    seq = root / "sequences" / "00"
    for sub in ("image_2", "image_3", "velodyne"):
        (seq / sub).mkdir(parents=True)
    (root / "poses").mkdir()
    (seq / "calib.txt").write_text("".join(f"{k}: {' '.join(f'{v:.12e}' for v in vals)}\n" for k, vals in P_KITTI.items()))
    poses = [street_pose(i) for i in range(KITTI_FRAMES)]
    np.savetxt(root / "poses" / "00.txt", np.array([p[:3].reshape(12) for p in poses]), fmt="%.9e")
    calib = kraw.read_calib(seq / "calib.txt")
    for i, pose in enumerate(poses):
        lidar_scan(pose @ calib.Tr).tofile(seq / "velodyne" / f"{i:06d}.bin")
        for folder, name in (("image_2", "P2"), ("image_3", "P3")):
            K, cam_from_cam0 = calib.camera(name)
            colour, _ = render(pose @ geometry.invert(cam_from_cam0), K, *KITTI_SIZE, STREET, STREET_CELL)
            cv2.imwrite(str(seq / folder / f"{i:06d}.png"), cv2.cvtColor(colour, cv2.COLOR_RGB2BGR))
    return root


KITTI_CONFIG = PrepareConfig(voxel=0.05, min_overlap=0.1)


@pytest.fixture(scope="module")
def kitti_left(kitti_raw, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("kitti_left")
    prepare(CONVERTERS.get("kitti")(kitti_raw, {"fuse_scans": 2}), out, KITTI_CONFIG, progress=False)
    return out


def test_kitti_calib_camera_model(kitti_raw):
    calib = kraw.read_calib(kitti_raw / "sequences" / "00" / "calib.txt")
    for name in ("P2", "P3"):
        K, cam_from_cam0 = calib.camera(name)
        P = np.array(P_KITTI[name]).reshape(3, 4)
        np.testing.assert_allclose(K @ np.hstack([np.eye(3), cam_from_cam0[:3, 3:]]), P, atol=1e-9)  # P = K [I | t]
    assert calib.camera("P3")[1][0, 3] == pytest.approx(-337.2877 / 718.856 - 607.1928 * 0.004915215 / 718.856, abs=1e-9)
    assert kitti.split_of("00", "corri2p") == "train" and kitti.split_of("09", "corri2p") == "test"
    assert [kitti.split_of(s, "matr") for s in ("05", "06", "08")] == ["train", "val", "test"]


def test_kitti_samples(kitti_raw, kitti_left):
    samples = list(SampleReader(kitti_left))
    assert [s.frame for s in samples] == list(range(KITTI_FRAMES))
    K_src = np.array(P_KITTI["P2"]).reshape(3, 4)[:, :3]
    offset_x, offset_y = (1241 - 640) // 2, (376 - 480) // 2  # 300 columns cropped, 52 rows padded
    for s in samples:
        assert (s.split, s.sequence, s.depth) == ("train", "image_2", None)
        assert s.source["crop_pad"] == {"offset_x": 300, "offset_y": -52, "source_width": 1241, "source_height": 376}
        np.testing.assert_array_equal(s.intrinsics, K_src - np.array([[0, 0, offset_x], [0, 0, offset_y], [0, 0, 0]]))
        raw = cv2.cvtColor(cv2.imread(str(kitti_raw / "sequences/00/image_2" / f"{s.frame:06d}.png")), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(s.image[52:428], raw[:, 300:940])
        assert not s.image[:52].any() and not s.image[428:].any()
        # the cloud is in a random frame re-centred on it: composed with T_cloud_from_world, the GT is camera 2's pose
        T_cloud_world = np.array(s.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)
        cam_from_cam0 = kraw.read_calib(kitti_raw / "sequences/00/calib.txt").camera("P2")[1]
        assert s.source["cloud_frame"]["frame"] == "random" and not geometry.is_near_identity(s.T_cam_from_cloud, 30, 1.0)
        np.testing.assert_allclose(s.T_cam_from_cloud @ T_cloud_world, cam_from_cam0 @ geometry.invert(street_pose(s.frame)), atol=1e-9)
        assert np.linalg.norm(s.points.mean(axis=0)) < 2.0  # re-centred: float32 keeps its precision far from the origin
        assert s.source["fused_scans"] == [j for j in range(s.frame - 2, s.frame + 3) if 0 <= j < KITTI_FRAMES]
        coloured = s.colors.astype(int).sum(1) > 0
        assert s.source["uncoloured_points"] == int((~coloured).sum())
        uv, _ = geometry.project(geometry.transform(s.T_cam_from_cloud, s.points.astype(np.float64)), s.intrinsics)
        in_image = (uv[:, 0] > -0.5) & (uv[:, 0] < 639.5) & (uv[:, 1] > 51.5) & (uv[:, 1] < 427.5)
        assert 0.5 < in_image.mean() < 1  # the rest lies in the 40 px margin around the real image area
        assert coloured[in_image].mean() > 0.9
        # Fusion chain: a coloured point's colour is the texture at its world position (checked within
        # 20 m, where a pixel's footprint on the road stays well below a texture cell).
        world = geometry.transform(geometry.invert(T_cloud_world), s.points.astype(np.float64))
        near = coloured & (geometry.transform(geometry.invert(street_pose(s.frame)), world)[:, 2] < 20)
        assert np.mean(np.abs(texture(world[near], STREET_CELL).astype(int) - s.colors[near].astype(int)).max(1) <= 10) > 0.93
        check_projection(s, max_colour_diff=10)
    validate_ok(kitti_left)


def test_kitti_right_camera_scale_and_lidar_frame(kitti_raw, kitti_left, tmp_path):
    options = {"fuse_scans": 2, "camera": "right", "max_depth_scale": 5.0, "cloud_frame": "lidar"}
    prepare(CONVERTERS.get("kitti")(kitti_raw, options), tmp_path, KITTI_CONFIG, progress=False)
    calib = kraw.read_calib(kitti_raw / "sequences" / "00" / "calib.txt")
    _, cam_from_cam0 = calib.camera("P3")
    for s in SampleReader(tmp_path):
        scale = s.source["cloud_scale"]
        assert s.sequence == "image_3" and 0 < scale < 1
        assert np.linalg.norm(s.points, axis=1).max() == pytest.approx(5.0, rel=1e-5)
        expected = cam_from_cam0 @ calib.Tr
        expected[:3, 3] *= scale
        np.testing.assert_allclose(s.T_cam_from_cloud, expected, atol=1e-8)  # Tr is orthonormal to 1e-7 only: inv(inv(Tr)) != Tr exactly
        # dividing points and translation by the scale gives metres: the cloud back in cam0 is on the texture
        metres = geometry.transform(calib.Tr, s.points.astype(np.float64) / scale)
        near = (s.colors.astype(int).sum(1) > 0) & (geometry.transform(geometry.invert(calib.Tr), metres)[:, 2] < 20)
        world = geometry.transform(street_pose(s.frame), metres[near])
        assert np.mean(np.abs(texture(world, STREET_CELL).astype(int) - s.colors[near].astype(int)).max(1) <= 10) > 0.93
        check_projection(s, max_colour_diff=10)
    validate_ok(tmp_path)


def test_kitti_corrupt_scan(kitti_raw, tmp_path):
    raw = tmp_path / "raw"
    for path in kitti_raw.rglob("*"):
        if path.is_file():
            target = raw / path.relative_to(kitti_raw)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(path.read_bytes()[:-5] if path.name == "000003.bin" else path.read_bytes())
    with pytest.raises(ConversionError, match="corrupt_scan.*000003.bin"):
        prepare(CONVERTERS.get("kitti")(raw, {"fuse_scans": 1}), tmp_path / "strict", PrepareConfig(strict=True, voxel=0.1), progress=False)
    prepare(CONVERTERS.get("kitti")(raw, {"fuse_scans": 1}), tmp_path / "out", PrepareConfig(voxel=0.1, min_overlap=0.1), progress=False)
    entry = read_manifest(tmp_path / "out" / "kitti")["scenes"]["00"]
    assert entry["skipped"] == {"corrupt_scan": 1}
    samples = {s.frame: s for s in SampleReader(tmp_path / "out")}
    assert sorted(samples) == [0, 1, 2, 4]
    assert samples[2].source["fused_scans"] == [1, 2] and samples[2].source["missing_scans"] == {"3": "corrupt_scan"}


# --- on `i2pbench synth` output ------------------------------------------------------------------------
def test_scannet_on_synth(tmp_path):
    synth = pytest.importorskip("i2pbench.synth")
    raw = tmp_path / "raw"
    synth.synthesize(raw, "scannet", scenes=1, frames=4, seed=3)
    lost = synth.read_manifest(raw)["scenes"][0]["lost_frames"]
    prepare(CONVERTERS.get("scannet")(raw), tmp_path / "out", PrepareConfig(fragment_frames=4, voxel=0.03, min_overlap=0.1), progress=False)
    entry = read_manifest(tmp_path / "out" / "scannet")["scenes"]["scene0000_00"]
    assert entry["skipped"] == {"lost_tracking": len(lost)}
    samples = list(SampleReader(tmp_path / "out"))
    assert sorted(s.frame for s in samples) == [k for k in range(4) if k not in lost]
    for s in samples:
        check_projection(s, max_colour_diff=50)
    validate_ok(tmp_path / "out")


def test_kitti_on_synth_object_ids(tmp_path):
    """The GT pose maps each cloud point onto a pixel showing the object the LiDAR hit there (the
    synth oracle's ids per scan point and per pixel), and a 1-degree error breaks that."""
    synth = pytest.importorskip("i2pbench.synth")
    raw = tmp_path / "raw"
    synth.synthesize(raw, "kitti", scenes=1, frames=3, seed=5)
    prepare(CONVERTERS.get("kitti")(raw, {"fuse_scans": 1}), tmp_path / "out", PrepareConfig(voxel=0.05, min_overlap=0.1), progress=False)
    samples = list(SampleReader(tmp_path / "out"))
    assert [s.frame for s in samples] == [0, 1, 2]
    seq = kraw.KittiSequence.open(raw, "00", "left")
    for s in samples:
        # object id of each stored point: that of the nearest raw point of the fused scans
        scans, ids = [], []
        for j in s.source["fused_scans"]:
            scans.append(geometry.transform(geometry.invert(seq.poses[s.frame]) @ seq.poses[j] @ seq.calib.Tr, kraw.read_scan(seq.scan_path(j)).astype(np.float64)))
            ids.append(synth.read_oracle(seq.scan_path(j)))
        distance, nearest = cKDTree(np.concatenate(scans)).query(cam0_points(s, seq))
        point_ids = np.concatenate(ids)[nearest]
        pixel_ids = synth.read_oracle(seq.image_path(s.frame))

        def agreement(T):
            uv, _ = geometry.project(geometry.transform(T, s.points.astype(np.float64)), s.intrinsics)
            col, row, inside = geometry.pixel_index(uv + [s.source["crop_pad"]["offset_x"], s.source["crop_pad"]["offset_y"]], *KITTI_SIZE)
            keep = inside & (distance < 0.05)
            return np.mean(pixel_ids[row[keep], col[keep]] == point_ids[keep])

        good = agreement(s.T_cam_from_cloud)
        assert good > 0.9
        assert agreement(geometry.make_pose(Rotation.from_euler("y", 1, degrees=True).as_matrix(), [0, 0, 0]) @ s.T_cam_from_cloud) < good - 0.05
    validate_ok(tmp_path / "out")


def cam0_points(sample, seq: kraw.KittiSequence) -> np.ndarray:
    """A KITTI sample's points in its frame's rectified cam0 coordinates (via the recorded cloud frame)."""
    T_cloud_world = np.array(sample.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)
    return geometry.transform(geometry.invert(seq.poses[sample.frame]) @ geometry.invert(T_cloud_world), sample.points.astype(np.float64))


# --- KITTI real sample (../shared/realdata) --------------------------------------------------------
def real_kitti(realdata: Path) -> kraw.KittiSequence:
    root = realdata / "kitti_odometry" / "otf-calibnet_seq00"
    if not (root / "dataset" / "sequences" / "00" / "velodyne").is_dir():
        pytest.skip("KITTI real sample not found")
    return kraw.KittiSequence.open(root, "00", "right")


def test_kitti_real_projection_on_structures(realdata):
    """LiDAR scans land inside image_3 through P3 @ Tr, and their depth edges sit on image edges: the
    image gradient at projected range discontinuities is highest at the true calibration."""
    seq = real_kitti(realdata)
    K, cam_from_cam0 = seq.calib.camera("P3")
    for frame in (1, 5):
        scan = kraw.read_scan(seq.scan_path(frame)).astype(np.float64)
        uv, z = geometry.project(geometry.transform(cam_from_cam0 @ seq.calib.Tr, scan), K)
        _, _, inside = geometry.pixel_index(uv, *KITTI_SIZE)
        assert inside.sum() > 15_000 and inside.sum() / (z > 0).sum() > 0.25  # measured: ~19k, 31 %
        grey = cv2.imread(str(seq.image_path(frame)), cv2.IMREAD_GRAYSCALE).astype(np.float32)
        gradient = cv2.magnitude(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
        rng = np.linalg.norm(scan, axis=1)
        before, after = np.r_[rng[0], rng[:-1]], np.r_[rng[1:], rng[-1]]
        edge = (before - rng > 1.0) | (after - rng > 1.0)  # foreground side of a range jump along the ring

        def edge_contrast(shift):
            col, row, ok = geometry.pixel_index(uv + np.array(shift), *KITTI_SIZE)
            ok &= z > 0
            return gradient[row[ok & edge], col[ok & edge]].mean() / gradient[row[ok], col[ok]].mean()

        true = edge_contrast((0, 0))
        shifted = [edge_contrast((dx, dy)) for dx in (-12, 0, 12) for dy in (-12, 0, 12) if (dx, dy) != (0, 0)]
        assert true > max(shifted) and true > np.mean(shifted) + 0.2  # 12 px off: along vertical poles the contrast drops least


def test_kitti_real_pose_compensation(realdata):
    """Scan i+1 moved into frame i with the poses lies on scan i much more tightly than without them
    (median and 90th-percentile nearest-neighbour distance of above-road points within 40 m)."""
    seq = real_kitti(realdata)
    for i in (1, 3):
        tree = cKDTree(geometry.transform(seq.calib.Tr, kraw.read_scan(seq.scan_path(i)).astype(np.float64)))
        scan = kraw.read_scan(seq.scan_path(i + 1)).astype(np.float64)
        stats = {}
        for name, T in (("poses", geometry.invert(seq.poses[i]) @ seq.poses[i + 1] @ seq.calib.Tr), ("none", seq.calib.Tr)):
            moved = geometry.transform(T, scan)
            structure = (moved[:, 1] < 1.0) & (np.linalg.norm(moved, axis=1) < 40)  # cam0 y points down; road at +1.65 m
            d = tree.query(moved[structure])[0]
            stats[name] = (np.median(d), np.percentile(d, 90))
        assert stats["poses"][0] < 0.08 and stats["poses"][0] < 0.6 * stats["none"][0]
        assert stats["poses"][1] < 0.5 * stats["none"][1]


def test_kitti_real_prepare(realdata, tmp_path):
    seq = real_kitti(realdata)
    converter = CONVERTERS.get("kitti")(seq.root.parents[2], {"camera": "right", "fuse_scans": 1})
    prepare(converter, tmp_path, PrepareConfig(voxel=0.05), progress=False)
    samples = list(SampleReader(tmp_path))
    assert [s.frame for s in samples] == [1, 2, 3, 4, 5]
    for s in samples:
        assert s.image.shape == (480, 640, 3) and s.source["crop_pad"]["offset_x"] == 300
        assert s.source["uncoloured_points"] < 0.3 * len(s.points)
        assert s.overlap > 0.5
    assert samples[0].source["fused_scans"] == [1, 2]  # scan 0 is not in the sample
    validate_ok(tmp_path)


# --- plain RGB-D folders --------------------------------------------------------------------------------
K_FOLDER = np.array([[600.0, 0, 330.5], [0, 610.0, 235.25], [0, 0, 1]])  # fx != fy, cx != cy: catches a transposed K


def write_capture(folder: Path, poses: str, depth_scale: float, stems: list[str]) -> None:
    """A capture of the room: colour/depth PNGs, intrinsics and poses in the requested form."""
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    lines = []
    for k, stem in enumerate(stems):
        pose = room_pose(k)
        colour, depth = render(pose, K_FOLDER, 640, 480, ROOM, ROOM_CELL)
        cv2.imwrite(str(folder / "color" / f"{stem}.png"), cv2.cvtColor(colour, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth" / f"{stem}.png"), np.round(depth * depth_scale).astype(np.uint16))
        if poses == "files":
            (folder / "pose").mkdir(exist_ok=True)
            np.savetxt(folder / "pose" / f"{stem}.txt", pose)
        x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
        lines.append(f"{float(stem) + 0.004:.6f} {pose[0, 3]} {pose[1, 3]} {pose[2, 3]} {x} {y} {z} {w}")
    if poses == "trajectory":
        (folder / "trajectory.txt").write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(lines[:-1]) + "\n")  # last frame: no pose
        (folder / "intrinsic.json").write_text(json.dumps({"width": 640, "height": 480, "intrinsic_matrix": K_FOLDER.T.reshape(9).tolist()}))
    else:
        np.savetxt(folder / "K.txt", K_FOLDER)


def test_rgbd_folder_trajectory_and_json(tmp_path):
    stems = ["1700000000.000000", "1700000000.100000", "1700000000.200000", "1700000000.300000"]
    write_capture(tmp_path / "raw" / "desk", "trajectory", 4000.0, stems)
    converter = CONVERTERS.get("rgbd-folder")(tmp_path / "raw", {"depth_scale": 4000.0})
    prepare(converter, tmp_path / "out", PrepareConfig(fragment_frames=4, voxel=0.03, min_overlap=0.1), progress=False)
    entry = read_manifest(tmp_path / "out" / "rgbd-folder")["scenes"]["desk"]
    assert entry["skipped"] == {"missing_pose": 1}  # the last frame has no trajectory pose within 0.02 s
    samples = list(SampleReader(tmp_path / "out"))
    assert len(samples) == 3 and {s.split for s in samples} == {"test"}
    for s in samples:
        np.testing.assert_allclose(s.intrinsics, K_FOLDER)
        assert s.depth_scale == 4000.0
        _, truth = render(room_pose(s.frame), K_FOLDER, 640, 480, ROOM, ROOM_CELL)
        assert np.abs(s.depth_m - truth)[truth > 0].max() < 1e-3
        check_projection(s)
    validate_ok(tmp_path / "out")


def test_rgbd_folder_pose_files_and_k_txt(tmp_path):
    write_capture(tmp_path / "cap", "files", 1000.0, ["0", "1", "2"])
    prepare(CONVERTERS.get("rgbd-folder")(tmp_path / "cap"), tmp_path / "out", PrepareConfig(fragment_frames=3, voxel=0.03, min_overlap=0.1), progress=False)
    samples = list(SampleReader(tmp_path / "out"))
    assert [s.frame for s in samples] == [0, 1, 2]
    for s in samples:
        T_cloud_world = np.array(s.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)
        np.testing.assert_allclose(s.T_cam_from_cloud, geometry.invert(room_pose(s.frame)) @ geometry.invert(T_cloud_world), atol=1e-6)
        check_projection(s)


def test_rgbd_folder_without_poses(tmp_path):
    write_capture(tmp_path / "cap", "none", 1000.0, ["0", "1"])
    with pytest.raises(ConversionError, match="no poses.*--pairing single"):
        prepare(CONVERTERS.get("rgbd-folder")(tmp_path / "cap"), tmp_path / "out", PrepareConfig(), progress=False)
    prepare(CONVERTERS.get("rgbd-folder")(tmp_path / "cap"), tmp_path / "out", PrepareConfig(pairing="single", voxel=0.03), progress=False)
    samples = list(SampleReader(tmp_path / "out"))
    assert len(samples) == 2
    for s in samples:
        # no poses: the world is the camera itself, so the cloud gets a random frame and the GT is its inverse
        T_cloud_world = np.array(s.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)
        assert s.source["cloud_frame"]["frame"] == "random" and not geometry.is_near_identity(s.T_cam_from_cloud, 5, 0.05)
        np.testing.assert_allclose(s.T_cam_from_cloud, geometry.invert(T_cloud_world), atol=1e-12)
        check_projection(s)
    validate_ok(tmp_path / "out")


def test_cli_prepare_kitti_options(kitti_raw, tmp_path):
    from typer.testing import CliRunner

    from i2pbench.cli import app

    args = ["prepare", "kitti", "--raw", str(kitti_raw), "--out", str(tmp_path), "--camera", "right", "--fuse-scans", "1",
            "--max-depth-scale", "5", "--fov-margin", "0", "--voxel", "0.1", "--stride", "3", "--quiet"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "2 samples written" in result.output
    parameters = read_manifest(tmp_path / "kitti")["parameters"]["options"]
    assert parameters | {"camera": "right", "fuse_scans": 1, "max_depth_scale": 5.0, "fov_margin": 0} == parameters
    samples = list(SampleReader(tmp_path))
    assert [s.frame for s in samples] == [0, 3] and all(s.source["cloud_scale"] < 1 for s in samples)
    bad = CliRunner().invoke(app, ["prepare", "scannet", "--raw", str(kitti_raw), "--out", str(tmp_path), "--camera", "right"])
    assert bad.exit_code == 2 and "camera" in bad.output
