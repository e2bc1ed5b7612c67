"""Washington RGB-D Scenes v2 layout: `imgs/scene_XX/NNNNN-{color,depth}.png`, `pc/XX.pose`, `pc/XX.ply`.

K = 570.3/570.3/320/240 for both images (registered). Depth: uint16, metres = value / 10000 (the
scale measured on the real scene_01 sample: fusing its frames 0/50/100 with the poses is tightest
at /10000, median NN 6-10 mm, against 0.35-1.2 m at /1000), 0 = missing, so at most 6.5535 m.
`XX.pose`: one line per frame `qw qx qy qz tx ty tz ` (scalar FIRST, camera-to-world, `%g` numbers
and a trailing space like the originals); the world is the first camera (frame 0 is the identity).
`XX.ply`: the scene cloud (binary, float xyz + uchar rgb) fused from every frame's depth in that
world, one point per 1 cm voxel; its oracle ids are in `oracle/pc/XX.objects.npy`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from i2pbench.geometry import backproject, invert, transform
from i2pbench.synth.config import SynthConfig
from i2pbench.synth.layout import SynthLayout
from i2pbench.synth.oracle import write_image_ids, write_png, write_point_ids, write_text
from i2pbench.synth.render import PinholeCamera, drop_depth_edges, encode_depth, render_view
from i2pbench.synth.scene import build_room
from i2pbench.synth.trajectories import HandheldPath

CAMERA = PinholeCamera(570.3, 570.3, 320.0, 240.0, 640, 480)
DEPTH_SCALE = 10000.0
CLOUD_VOXEL_M = 0.01


def pose_line(T: np.ndarray) -> str:
    """`qw qx qy qz tx ty tz ` with 6 significant digits, quaternion with qw >= 0."""
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    q = np.array([w, x, y, z]) * (1 if w >= 0 else -1)
    return " ".join(f"{v:g}" for v in (*q, *T[:3, 3])) + " \n"


def voxel_first(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices of the first point in each occupied voxel (keeps exact colours and ids)."""
    cells = np.floor(points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, first = np.unique(keys, return_index=True)
    return np.sort(first)


def write_ply(path: Path, points: np.ndarray, colors: np.ndarray) -> None:
    """A binary PLY with float x y z and uchar red green blue."""
    import open3d as o3d

    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(np.float32)))
    cloud.point.colors = o3d.core.Tensor(colors.astype(np.uint8))
    path.parent.mkdir(parents=True, exist_ok=True)
    o3d.t.io.write_point_cloud(str(path), cloud)


def write_scene(rawdir: Path, index: int, frames: int, rng: np.random.Generator, config: SynthConfig) -> dict:
    """Render scene_XX: frames, poses relative to frame 0, and the fused scene cloud."""
    number = f"{index + 1:02d}"
    scene, centre = build_room(rng, config)
    path = HandheldPath(centre, config, rng)
    world_from_first = path.pose(0)
    native_from_world = invert(world_from_first)
    pose_lines, clouds = [], []
    for i in range(frames):
        T = native_from_world @ path.pose(i)
        view = render_view(scene, CAMERA, world_from_first @ T, config.shading_ambient)
        depth = encode_depth(drop_depth_edges(view.depth, config.depth_edge_jump_m), DEPTH_SCALE, config.depth_max_m)
        base = f"imgs/scene_{number}/{i:05d}"
        write_png(rawdir / f"{base}-color.png", view.rgb)
        write_png(rawdir / f"{base}-depth.png", depth)
        write_image_ids(rawdir, f"{base}-color.png", view.ids)
        write_image_ids(rawdir, f"{base}-depth.png", view.ids)
        pose_lines.append(pose_line(T))
        points, uv = backproject(depth / DEPTH_SCALE, CAMERA.K)
        points, uv = points[::4], uv[::4].astype(int)  # a quarter of the pixels is plenty for a 1 cm cloud
        cols, rows = uv[:, 0], uv[:, 1]
        clouds.append((transform(T, points.astype(np.float64)), view.rgb[rows, cols], view.ids[rows, cols]))
    write_text(rawdir / f"pc/{number}.pose", "".join(pose_lines))
    points, colors, ids = (np.concatenate(parts) for parts in zip(*clouds))
    keep = voxel_first(points, CLOUD_VOXEL_M)
    write_ply(rawdir / f"pc/{number}.ply", points[keep], colors[keep])
    write_point_ids(rawdir, f"pc/{number}.ply", ids[keep])
    return {
        "name": f"scene_{number}",
        "path": f"imgs/scene_{number}",
        "sequences": [f"scene_{number}"],
        "intrinsics": {"color": CAMERA.K.tolist(), "depth": CAMERA.K.tolist()},
        "T_native_from_world": native_from_world.tolist(),
        "cloud_points": int(len(keep)),
        "objects": scene.describe(),
    }


class RgbdV2Layout(SynthLayout):
    """Synthetic RGB-D Scenes v2 raw data (`i2pbench synth --layout rgbdv2`): see the module docstring."""

    name = "rgbdv2"

    seed_code = 2
    write_scene = staticmethod(write_scene)
