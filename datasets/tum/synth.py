"""TUM RGB-D layout: `rgbd_dataset_freiburgN_<name>/{rgb/, depth/, rgb.txt, depth.txt, groundtruth.txt}`.

Scenes cycle through freiburg 1, 2, 3 and use that camera's published intrinsics; fr1 and fr2 are
rendered WITH their published lens distortion (OpenCV k1 k2 p1 p2 k3), as the real images are, so a
converter must undistort them; fr3 is distortion-free. Colour 640x480 8-bit PNG; depth 640x480
uint16, metres = value / 5000, 0 = missing, registered to colour (rendered through the same
distorted colour camera at the same pose). File names are Unix timestamps with 6 decimals; rgb frames come every
`tum_frame_period_s` (small jitter), each depth timestamp is offset from its rgb one by up to
+-0.015 s (both images show the pose at the rgb time). `groundtruth.txt` samples the same smooth
path at ~100 Hz from 1.5 s before the first image to 0.5 s after the last, as
`timestamp tx ty tz qx qy qz qw` (scalar last, camera-to-world, 4 decimals like the originals).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from i2pbench.synth.config import SynthConfig
from i2pbench.synth.layout import SynthLayout
from i2pbench.synth.oracle import write_image_ids, write_png, write_text
from i2pbench.synth.render import PinholeCamera, drop_depth_edges, encode_depth, render_view
from i2pbench.synth.scene import build_room
from i2pbench.synth.trajectories import HandheldPath

# The published TUM calibrations: fr1 and fr2 images carry lens distortion (k1 k2 p1 p2 k3), fr3 none.
CAMERAS = {
    1: PinholeCamera(517.3, 516.5, 318.6, 255.3, 640, 480, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    2: PinholeCamera(520.9, 521.0, 325.1, 249.7, 640, 480, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    3: PinholeCamera(535.4, 539.2, 320.1, 247.6, 640, 480),
}
DEPTH_SCALE = 5000.0
FIRST_TIMESTAMP = 1305031102.175304
GT_RATE_HZ = 100.0


def list_text(title: str, bag: str, entries: list[tuple[str, str]]) -> str:
    """rgb.txt / depth.txt: three `#` header lines, then `timestamp filename` lines."""
    header = f"# {title}\n# file: '{bag}'\n# timestamp filename\n"
    return header + "".join(f"{ts} {name}\n" for ts, name in entries)


def groundtruth_text(bag: str, times: np.ndarray, poses: list[np.ndarray]) -> str:
    """groundtruth.txt with quaternions scalar-last, sign kept continuous along the trajectory."""
    lines = [f"# ground truth trajectory\n# file: '{bag}'\n# timestamp tx ty tz qx qy qz qw\n"]
    previous = None
    for t, T in zip(times, poses):
        q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x y z w
        if previous is not None and np.dot(q, previous) < 0:
            q = -q
        previous = q
        lines.append(f"{t:.4f} " + " ".join(f"{v:.4f}" for v in (*T[:3, 3], *q)) + "\n")
    return "".join(lines)


def write_scene(rawdir: Path, index: int, frames: int, rng: np.random.Generator, config: SynthConfig) -> dict:
    """Render one TUM sequence of `frames` rgb/depth pairs with its ground truth."""
    freiburg = index % 3 + 1
    camera = CAMERAS[freiburg]
    name = f"rgbd_dataset_freiburg{freiburg}_synth_room{index + 1:02d}"
    bag = f"{name}.bag"
    scene, centre = build_room(rng, config)
    path = HandheldPath(centre, config, rng)
    period = config.tum_frame_period_s
    t0 = FIRST_TIMESTAMP + 3600.0 * index
    rgb_times = np.round(t0 + period * np.arange(frames) + rng.uniform(-0.002, 0.002, frames), 6)
    depth_times = np.round(rgb_times + rng.uniform(-0.015, 0.015, frames), 6)
    rgb_entries, depth_entries = [], []
    for i in range(frames):
        T = path.pose((rgb_times[i] - t0) / period)
        view = render_view(scene, camera, T, config.shading_ambient)
        depth = encode_depth(drop_depth_edges(view.depth, config.depth_edge_jump_m), DEPTH_SCALE, config.depth_max_m)
        rgb_name, depth_name = f"rgb/{rgb_times[i]:.6f}.png", f"depth/{depth_times[i]:.6f}.png"
        write_png(rawdir / name / rgb_name, view.rgb)
        write_png(rawdir / name / depth_name, depth)
        write_image_ids(rawdir, f"{name}/{rgb_name}", view.ids)
        write_image_ids(rawdir, f"{name}/{depth_name}", view.ids)
        rgb_entries.append((f"{rgb_times[i]:.6f}", rgb_name))
        depth_entries.append((f"{depth_times[i]:.6f}", depth_name))
    gt_times = np.arange(rgb_times[0] - 1.5, rgb_times[-1] + 0.5, 1.0 / GT_RATE_HZ)
    gt_times = np.round(gt_times + rng.uniform(-0.0005, 0.0005, len(gt_times)), 4)
    gt_poses = [path.pose((t - t0) / period) for t in gt_times]
    write_text(rawdir / name / "rgb.txt", list_text("color images", bag, rgb_entries))
    write_text(rawdir / name / "depth.txt", list_text("depth maps", bag, depth_entries))
    write_text(rawdir / name / "groundtruth.txt", groundtruth_text(bag, gt_times, gt_poses))
    return {
        "name": name,
        "path": name,
        "sequences": [name],
        "freiburg": freiburg,
        "intrinsics": {"color": camera.K.tolist(), "depth": camera.K.tolist()},
        "distortion": list(camera.distortion) if camera.distortion else None,
        "objects": scene.describe(),
    }


class TumLayout(SynthLayout):
    """Synthetic TUM RGB-D raw data (`i2pbench synth --layout tum`): see the module docstring."""

    name = "tum"

    seed_code = 1
    write_scene = staticmethod(write_scene)
