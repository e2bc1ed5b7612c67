"""KITTI odometry layout: `sequences/NN/{image_2,image_3,velodyne}/NNNNNN.*`, `calib.txt`, `times.txt`,
and `poses/NN.txt`.

A vehicle drives along a synthetic street at `street_step_m` per frame. The LiDAR (HDL-64-like,
64 beams from +2.0 to -24.8 deg, `lidar_azimuth_steps` per turn) writes float32 `x y z reflectance`
in the velodyne frame (x forward, y left, z up). The rectified cameras follow seq 00's geometry:
K = 718.856/607.1928/185.2157, 1241x376; cam0 sits 0.27 m ahead of and 0.08 m below the LiDAR
with a slightly tilted mount; image_2 (left colour) and image_3 (right colour) are cam0 shifted by
the offsets encoded in P2/P3's fourth column (`P_i = K [I | t_i]`, pixel = P_i Tr X_velo), so
cam_i = cam0 + t_i. image_0/image_1 (grey) are not written. `Tr` maps velodyne to cam0.
`poses/NN.txt`: 12 numbers per line, cam0 of frame i to cam0 of frame 0 (`%e`), `times.txt`: seconds
(`%e`) at ~10.4 Hz. Each scan is cast at one instant (no motion during the turn).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from i2pbench.geometry import invert, make_pose
from i2pbench.synth.config import SynthConfig
from i2pbench.synth.layout import SynthLayout
from i2pbench.synth.oracle import write_bytes, write_image_ids, write_png, write_point_ids, write_text
from i2pbench.synth.render import PinholeCamera, render_view, scan_lidar
from i2pbench.synth.scene import build_street
from i2pbench.synth.trajectories import DrivingPath

CAMERA = PinholeCamera(718.856, 718.856, 607.1928, 185.2157, 1241, 376)
# Offsets t_i of the rectified cameras from cam0 (P_i = K [I | t_i]): cam1 grey right, cam2/cam3 colour.
CAMERA_OFFSETS = {0: (0.0, 0.0, 0.0), 1: (-0.5372, 0.0, 0.0), 2: (0.0599, -0.0011, 0.0038), 3: (-0.4734, 0.0020, 0.0049)}
# Velodyne -> cam0: axis change (cam x = -velo y, cam y = -velo z, cam z = velo x), a small mount tilt,
# and cam0's position in the velodyne frame.
VELO_TO_CAM_AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
MOUNT_TILT_DEG = (0.4, -0.45, 0.05)  # roll, pitch, yaw of the camera rig relative to the LiDAR
CAM0_IN_VELO = (0.27, -0.01, -0.08)
FRAME_PERIOD_S = 0.10365


def velo_to_cam0() -> np.ndarray:
    """Tr: 4x4 mapping velodyne points into rectified cam0."""
    R = VELO_TO_CAM_AXES @ Rotation.from_euler("xyz", MOUNT_TILT_DEG, degrees=True).as_matrix().T
    return make_pose(R, -R @ np.asarray(CAM0_IN_VELO))


def projection(i: int) -> np.ndarray:
    """P_i: 3x4 rectified projection of camera i."""
    return CAMERA.K @ np.hstack([np.eye(3), np.asarray(CAMERA_OFFSETS[i])[:, None]])


def calib_text() -> str:
    """calib.txt: `P0:`..`P3:` and `Tr:`, 12 numbers each in `%.12e`."""
    rows = [(f"P{i}", projection(i)) for i in range(4)] + [("Tr", velo_to_cam0()[:3])]
    return "".join(f"{name}: " + " ".join(f"{v:.12e}" for v in M.ravel()) + "\n" for name, M in rows)


def write_scene(rawdir: Path, index: int, frames: int, rng: np.random.Generator, config: SynthConfig) -> dict:
    """Render sequence NN: stereo colour images, LiDAR scans, calibration, times and poses."""
    seq = f"{index:02d}"
    scene = build_street(rng, config, frames * config.street_step_m)
    path = DrivingPath(config, rng)
    cam0_from_velo = velo_to_cam0()  # Tr
    root = rawdir / "sequences" / seq
    world_from_cam0_first = path.pose(0) @ invert(cam0_from_velo)
    pose_lines = []
    for i in range(frames):
        world_from_velo = path.pose(i)
        world_from_cam0 = world_from_velo @ invert(cam0_from_velo)
        for cam, folder in ((2, "image_2"), (3, "image_3")):
            world_from_cam = world_from_cam0 @ make_pose(np.eye(3), -np.asarray(CAMERA_OFFSETS[cam]))
            view = render_view(scene, CAMERA, world_from_cam, config.shading_ambient)
            write_png(root / folder / f"{i:06d}.png", view.rgb)
            write_image_ids(rawdir, f"sequences/{seq}/{folder}/{i:06d}.png", view.ids)
        scan = scan_lidar(scene, world_from_velo, config.lidar_azimuth_steps, config.lidar_min_range_m, config.lidar_max_range_m)
        points = np.hstack([scan.points, scan.reflectance[:, None]]).astype("<f4")
        write_bytes(root / "velodyne" / f"{i:06d}.bin", points.tobytes())
        write_point_ids(rawdir, f"sequences/{seq}/velodyne/{i:06d}.bin", scan.ids)
        pose = invert(world_from_cam0_first) @ world_from_cam0
        pose_lines.append(" ".join(f"{v:e}" for v in pose[:3].ravel()) + "\n")
    times = np.maximum(FRAME_PERIOD_S * np.arange(frames) + np.r_[0.0, rng.normal(0, 2e-4, frames - 1)], 0)
    write_text(root / "calib.txt", calib_text())
    write_text(root / "times.txt", "".join(f"{t:e}\n" for t in times))
    write_text(rawdir / "poses" / f"{seq}.txt", "".join(pose_lines))
    return {
        "name": seq,
        "path": f"sequences/{seq}",
        "sequences": [seq],
        "intrinsics": {"color": CAMERA.K.tolist()},
        "T_native_from_world": invert(world_from_cam0_first).tolist(),
        "objects": scene.describe(),
    }


class KittiLayout(SynthLayout):
    """Synthetic KITTI odometry raw data (`i2pbench synth --layout kitti`): see the module docstring."""

    name = "kitti"

    seed_code = 4
    write_scene = staticmethod(write_scene)
