"""ScanNet v2 SensReader-export layout: `<scene>/{color/<i>.jpg, depth/<i>.png, pose/<i>.txt, intrinsic/}`.

Scenes are named `scene%04d_00`; file names are unpadded frame indices. Colour: 1296x968 JPEG from
typical ScanNet colour intrinsics (f=1170.19, c=(647.75, 483.75)); depth: 640x480 uint16 millimetres,
0 = missing, rendered from the depth camera's own intrinsics (f=571.62, c=(319.5, 239.5)) at the same
pose. `intrinsic/{intrinsic,extrinsic}_{color,depth}.txt` are 4x4 (`%f`, as SensReader writes them);
both extrinsics are the identity. `pose/<i>.txt`: 4x4 camera-to-world `%f`; `scannet_lost_frames`
frames (never frame 0) have every entry `-inf`, as ScanNet writes frames where tracking failed;
their colour and depth files still exist. World frame: the generator's (z up, like ScanNet's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from i2pbench.synth.config import SynthConfig
from i2pbench.synth.layout import SynthLayout
from i2pbench.synth.oracle import write_image_ids, write_jpeg, write_png, write_text
from i2pbench.synth.render import PinholeCamera, drop_depth_edges, encode_depth, render_view
from i2pbench.synth.scene import build_room
from i2pbench.synth.trajectories import HandheldPath

COLOUR_CAMERA = PinholeCamera(1170.187988, 1170.187988, 647.75, 483.75, 1296, 968)
DEPTH_CAMERA = PinholeCamera(571.623718, 571.623718, 319.5, 239.5, 640, 480)


def matrix_text(M: np.ndarray) -> str:
    """A 4x4 matrix as SensReader writes it: rows of `%f` separated by spaces."""
    return "".join(" ".join(f"{v:f}" for v in row) + "\n" for row in M)


def _intrinsic4(camera: PinholeCamera) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = camera.K
    return M


def write_scene(rawdir: Path, index: int, frames: int, rng: np.random.Generator, config: SynthConfig) -> dict:
    """Render one exported ScanNet scene."""
    name = f"scene{index:04d}_00"
    scene, centre = build_room(rng, config)
    path = HandheldPath(centre, config, rng)
    lost_count = min(config.scannet_lost_frames, frames - 1)
    lost = sorted(int(i) for i in rng.choice(np.arange(1, frames), lost_count, replace=False))
    root = rawdir / name
    for i in range(frames):
        T = path.pose(i)
        colour = render_view(scene, COLOUR_CAMERA, T, config.shading_ambient)
        depth = render_view(scene, DEPTH_CAMERA, T, config.shading_ambient, colour=False)
        write_jpeg(root / f"color/{i}.jpg", colour.rgb)
        write_png(root / f"depth/{i}.png", encode_depth(drop_depth_edges(depth.depth, config.depth_edge_jump_m), 1000.0, config.depth_max_m))
        write_text(root / f"pose/{i}.txt", matrix_text(np.full((4, 4), -np.inf) if i in lost else T))
        write_image_ids(rawdir, f"{name}/color/{i}.jpg", colour.ids)
        write_image_ids(rawdir, f"{name}/depth/{i}.png", depth.ids)
    write_text(root / "intrinsic/intrinsic_color.txt", matrix_text(_intrinsic4(COLOUR_CAMERA)))
    write_text(root / "intrinsic/intrinsic_depth.txt", matrix_text(_intrinsic4(DEPTH_CAMERA)))
    write_text(root / "intrinsic/extrinsic_color.txt", matrix_text(np.eye(4)))
    write_text(root / "intrinsic/extrinsic_depth.txt", matrix_text(np.eye(4)))
    return {
        "name": name,
        "path": name,
        "sequences": [name],
        "lost_frames": lost,
        "true_poses_of_lost_frames": {str(i): path.pose(i).tolist() for i in lost},
        "intrinsics": {"color": COLOUR_CAMERA.K.tolist(), "depth": DEPTH_CAMERA.K.tolist()},
        "objects": scene.describe(),
    }


class ScanNetLayout(SynthLayout):
    """Synthetic ScanNet raw data (`i2pbench synth --layout scannet`): see the module docstring."""

    name = "scannet"

    seed_code = 3
    write_scene = staticmethod(write_scene)
