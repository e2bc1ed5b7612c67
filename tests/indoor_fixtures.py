"""Small raw datasets in the native layouts of 7-Scenes, TUM RGB-D and RGB-D Scenes v2, rendered
analytically (a textured box room with a cube in it) so converter tests control every file.

Colour is a smooth function of the world point, so a correct GT pose maps a cloud point onto a pixel of
the same colour; `pose_at(i)` is the camera-to-world pose of frame i (z forward, y down).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from i2pbench.geometry import invert, make_pose

ROOM_LO, ROOM_HI = np.array([-1.8, -1.0, -1.2]), np.array([1.8, 2.8, 1.1])  # every wall within 6 m
CUBE_LO, CUBE_HI = np.array([-0.6, 1.2, -0.4]), np.array([0.0, 1.8, 0.2])
# Camera axes in the world: x right = +x, y down = -z, z forward = +y.
R_BASE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
K_7S_COLOUR = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])
K_7S_DEPTH = np.array([[585.0, 0, 320.0], [0, 585.0, 240.0], [0, 0, 1]])
K_TUM_FR3 = np.array([[535.4, 0, 320.1], [0, 539.2, 247.6], [0, 0, 1]])
K_RGBDV2 = np.array([[570.3, 0, 320.0], [0, 570.3, 240.0], [0, 0, 1]])


def pose_at(i: float, seed: int = 0) -> np.ndarray:
    """Camera-to-world pose of frame i of a slow hand-held-like path (a few cm and degrees per frame)."""
    yaw, pitch = 0.035 * i + 0.2 * seed, -0.08 + 0.01 * np.sin(0.5 * i)
    R = Rotation.from_euler("zx", [yaw, pitch]).as_matrix() @ R_BASE
    t = np.array([0.04 * np.sin(0.4 * i) + 0.1 * seed, 0.03 * i, 0.02 * np.cos(0.3 * i)])
    return make_pose(R, t)


def colour_of(points: np.ndarray) -> np.ndarray:
    """RGB uint8 of world points: smooth stripes of ~0.5-0.8 m period, a different one per channel."""
    a = np.array([[2.0, 0.9, 4.1], [-3.3, 2.8, 0.7], [1.1, -4.0, 2.6]])
    return (127.5 + 100 * np.sin(points @ a.T + np.array([0.3, 1.9, 4.0]))).astype(np.uint8)


def render(T_world_cam: np.ndarray, K: np.ndarray, width: int = 640, height: int = 480, dist: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Colour (HxWx3 uint8) and z-depth (HxW float32 metres) of the room seen by a pinhole camera,
    or by one with OpenCV lens distortion `dist` (k1 k2 p1 p2 k3)."""
    with threadpool_limits(1):  # BLAS threads only slow these small products down on a shared machine
        return _render(T_world_cam, K, width, height, dist)


def _render(T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int, dist: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    if dist is None:
        x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    else:  # the ray each distorted pixel sees
        xy = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), K, dist).reshape(height, width, 2)
        x, y = xy[..., 0], xy[..., 1]
    rays = np.stack([x, y, np.ones_like(u)], -1).reshape(-1, 3)
    d = rays @ T_world_cam[:3, :3].T
    o = T_world_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo, t_hi = (ROOM_LO - o) / d, (ROOM_HI - o) / d
        t = np.min(np.where(d > 0, t_hi, np.where(d < 0, t_lo, np.inf)), axis=1)  # leaving the room
        c_lo, c_hi = (CUBE_LO - o) / d, (CUBE_HI - o) / d
        enter = np.max(np.minimum(c_lo, c_hi), axis=1)
        leave = np.min(np.maximum(c_lo, c_hi), axis=1)
    hit_cube = (enter < leave) & (enter > 0) & (enter < t)
    t = np.where(hit_cube, enter, t)  # rays have z = 1 in the camera, so t is the z-depth
    t[~np.isfinite(t)] = 0
    points = o + t[:, None] * d
    rgb = colour_of(points)
    rgb[hit_cube] = 255 - rgb[hit_cube]
    return rgb.reshape(height, width, 3), t.reshape(height, width).astype(np.float32)


def write_png(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = cv2.cvtColor(array, cv2.COLOR_RGB2BGR) if array.ndim == 3 else array
    assert cv2.imwrite(str(path), data)


def seven_scenes_pose_text(T: np.ndarray) -> str:
    """A pose.txt like the originals: `%.7e` with 3-digit exponents, tab separated, CRLF."""

    def number(x: float) -> str:
        mantissa, exponent = f"{x:.7e}".split("e")
        return f"{mantissa}e{exponent[0]}{int(exponent[1:]):03d}"

    return "".join("\t".join(number(x) for x in row) + "\t\r\n" for row in T)


def write_7scenes(root: Path, scene: str = "room", sequences: dict[int, str] | None = None, frames: int = 4, seed: int = 0) -> Path:
    """`root/<scene>/{TrainSplit.txt, TestSplit.txt, seq-XX/frame-XXXXXX.*}`; colour and depth rendered
    from their own intrinsics (not registered), depth in mm with 65535 where nothing was measured."""
    sequences = sequences or {1: "train", 2: "test"}
    folder = root / scene
    for k, split in sequences.items():
        for i in range(frames):
            T = pose_at(i, seed + k)
            rgb, _ = render(T, K_7S_COLOUR)
            _, depth = render(T, K_7S_DEPTH)
            depth_mm = np.round(depth * 1000).astype(np.uint16)
            depth_mm[:8] = 65535  # a band of invalid readings
            base = folder / f"seq-{k:02d}" / f"frame-{i:06d}"
            write_png(base.with_name(base.name + ".color.png"), rgb)
            write_png(base.with_name(base.name + ".depth.png"), depth_mm)
            base.with_name(base.name + ".pose.txt").write_bytes(seven_scenes_pose_text(T).encode())
    for split, name in (("train", "TrainSplit.txt"), ("test", "TestSplit.txt")):
        (folder / name).write_bytes("".join(f"sequence{k}\r\n" for k, s in sequences.items() if s == split).encode())
    return folder


TUM_T0 = 1305031102.175304


def write_tum(root: Path, name: str = "rgbd_dataset_freiburg3_room", frames: int = 6, K: np.ndarray = K_TUM_FR3, dist: np.ndarray | None = None) -> Path:
    """A TUM sequence of `frames` colour frames at 10 Hz. Ground truth (100 Hz, scalar-last quaternions)
    starts before the first frame and ends before the last one, which therefore has no pose; frame 2's
    depth is 0.05 s off, so it has no depth within 0.02 s. Depth timestamps are otherwise +5 ms.
    `dist` renders through that lens distortion (as the real fr1/fr2 images are)."""
    folder = root / name
    header = "# synthetic\n# file: 'synthetic.bag'\n# timestamp filename\n"
    rgb_lines, depth_lines = [header], [header]
    for i in range(frames):
        stamp = TUM_T0 + 0.1 * i
        rgb, depth = render(pose_at(i), K, dist=dist)
        d_stamp = stamp + (0.05 if i == 2 else 0.005)
        write_png(folder / "rgb" / f"{stamp:.6f}.png", rgb)
        write_png(folder / "depth" / f"{d_stamp:.6f}.png", np.round(depth * 5000).astype(np.uint16))
        rgb_lines.append(f"{stamp:.6f} rgb/{stamp:.6f}.png\n")
        depth_lines.append(f"{d_stamp:.6f} depth/{d_stamp:.6f}.png\n")
    (folder / "rgb.txt").write_text("".join(rgb_lines))
    (folder / "depth.txt").write_text("".join(depth_lines))
    gt = ["# ground truth trajectory\n# file: 'synthetic.bag'\n# timestamp tx ty tz qx qy qz qw\n"]
    for k in range(-50, 10 * (frames - 1) - 5):  # 0.5 s before the first frame, up to 0.05 s before the last
        T = pose_at(k / 10)
        q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x y z w
        gt.append(f"{TUM_T0 + 0.01 * k:.4f} " + " ".join(f"{x:.6f}" for x in (*T[:3, 3], *q)) + "\n")
    (folder / "groundtruth.txt").write_text("".join(gt))
    return folder


def write_rgbdv2(root: Path, scenes: tuple[int, ...] = (2, 9, 12), frames: int = 3, ply_for: tuple[int, ...] = ()) -> Path:
    """`root/rgbd-scenes-v2/{imgs/scene_XX/NNNNN-{color,depth}.png, pc/XX.pose}` with depth = 10000 * metres
    and poses `qw qx qy qz tx ty tz` relative to frame 0 (identity); `pc/XX.ply` for scenes in `ply_for`."""
    base = root / "rgbd-scenes-v2"
    (base / "pc").mkdir(parents=True, exist_ok=True)
    for number in scenes:
        lines, clouds = [], []
        T0 = pose_at(0, number)
        for i in range(frames):
            T = pose_at(2 * i, number)
            rgb, depth = render(T, K_RGBDV2)
            write_png(base / "imgs" / f"scene_{number:02d}" / f"{i:05d}-color.png", rgb)
            write_png(base / "imgs" / f"scene_{number:02d}" / f"{i:05d}-depth.png", np.round(depth * 10000).astype(np.uint16))
            rel = invert(T0) @ T
            qx, qy, qz, qw = Rotation.from_matrix(rel[:3, :3]).as_quat()
            lines.append(" ".join(f"{x:.6g}" for x in (qw, qx, qy, qz, *rel[:3, 3])) + " \n")
            if number in ply_for:
                u, v = np.meshgrid(np.arange(0, 640, 2), np.arange(0, 480, 2))
                z = depth[v, u]
                cam = np.stack([(u - 320.0) * z / 570.3, (v - 240.0) * z / 570.3, z], -1).reshape(-1, 3)
                clouds.append((cam @ rel[:3, :3].T + rel[:3, 3], rgb[v, u].reshape(-1, 3)))
        (base / "pc" / f"{number:02d}.pose").write_text("".join(lines))
        if clouds:
            import open3d as o3d

            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate([c[0] for c in clouds])))
            cloud.colors = o3d.utility.Vector3dVector(np.concatenate([c[1] for c in clouds]) / 255.0)
            o3d.io.write_point_cloud(str(base / "pc" / f"{number:02d}.ply"), cloud.voxel_down_sample(0.01))
    return base
