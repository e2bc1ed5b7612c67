"""Microsoft 7-Scenes layout: `<scene>/{TrainSplit.txt, TestSplit.txt, seq-XX/frame-XXXXXX.*}`.

Colour: 640x480 PNG from f=525, c=(320, 240). Depth: 640x480 uint16 millimetres rendered from the
depth camera's OWN intrinsics f=585, c=(320, 240) at the same pose (identity extrinsic), so colour
and depth are not registered, as in the real data. Invalid depth follows the real stairs frames:
0 on the far side of depth jumps and in the rightmost 8 columns (8-9 % of their pixels), 65535 where
nothing returned (beyond `depth_max_m`; real frames show it on 0-1.3 % of pixels). `pose.txt`: 4x4
camera-to-world, tab separated `%.7e` with 3-digit exponents and CRLF line ends like the originals.
Odd-numbered sequences are listed in TestSplit.txt, the others in TrainSplit.txt (CRLF lines
`sequenceN`). The world frame is the generator's (z up).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from i2pbench.synth.config import SynthConfig
from i2pbench.synth.layout import SynthLayout
from i2pbench.synth.oracle import write_image_ids, write_png, write_text
from i2pbench.synth.render import PinholeCamera, drop_depth_edges, encode_depth, render_view
from i2pbench.synth.scene import build_room
from i2pbench.synth.trajectories import HandheldPath

COLOUR_CAMERA = PinholeCamera(525.0, 525.0, 320.0, 240.0, 640, 480)
DEPTH_CAMERA = PinholeCamera(585.0, 585.0, 320.0, 240.0, 640, 480)
# Invalid depth as the real frames show it: 0 in the shadows at depth jumps and in the sensor's
# rightmost 8 columns, 65535 where nothing returned (here: beyond `depth_max_m`).
SHADOW, NO_RETURN, SHADOW_BAND_COLUMNS = 0, 65535, 8


def format_number(value: float) -> str:
    """`%.7e` with a 3-digit exponent, right-aligned in 16 columns (` 9.3817085e-001`)."""
    mantissa, exponent = f"{value:.7e}".split("e")
    return f"{mantissa}e{exponent[0]}{int(exponent[1:]):03d}".rjust(16)


def pose_text(T: np.ndarray) -> str:
    """A 7-Scenes pose.txt: four tab-separated rows, each ending with a tab and CRLF."""
    return "".join("\t".join(format_number(v) for v in row) + "\t\r\n" for row in T)


def write_scene(rawdir: Path, index: int, frames: int, rng: np.random.Generator, config: SynthConfig) -> dict:
    """Render one scene with `config.sequences_per_scene` sequences of `frames` frames."""
    name = f"room{index + 1:02d}"
    scene, centre = build_room(rng, config)
    sequences = []
    for k in range(1, config.sequences_per_scene + 1):
        path = HandheldPath(centre, config, rng)
        for i in range(frames):
            T = path.pose(i)
            colour = render_view(scene, COLOUR_CAMERA, T, config.shading_ambient)
            depth = render_view(scene, DEPTH_CAMERA, T, config.shading_ambient, colour=False)
            kept = drop_depth_edges(depth.depth, config.depth_edge_jump_m)
            depth_mm = encode_depth(kept, 1000.0, config.depth_max_m, NO_RETURN)
            depth_mm[(depth.depth > 0) & (kept == 0)] = SHADOW
            depth_mm[:, -SHADOW_BAND_COLUMNS:] = SHADOW
            base = f"{name}/seq-{k:02d}/frame-{i:06d}"
            write_png(rawdir / f"{base}.color.png", colour.rgb)
            write_png(rawdir / f"{base}.depth.png", depth_mm)
            write_text(rawdir / f"{base}.pose.txt", pose_text(T))
            write_image_ids(rawdir, f"{base}.color.png", colour.ids)
            write_image_ids(rawdir, f"{base}.depth.png", depth.ids)
        sequences.append(f"seq-{k:02d}")
    test = [k for k in range(1, config.sequences_per_scene + 1) if k % 2 == 1 and config.sequences_per_scene > 1]
    train = [k for k in range(1, config.sequences_per_scene + 1) if k not in test]
    write_text(rawdir / name / "TrainSplit.txt", "".join(f"sequence{k}\r\n" for k in train))
    write_text(rawdir / name / "TestSplit.txt", "".join(f"sequence{k}\r\n" for k in test))
    return {
        "name": name,
        "path": name,
        "sequences": sequences,
        "train_sequences": [f"seq-{k:02d}" for k in train],
        "test_sequences": [f"seq-{k:02d}" for k in test],
        "intrinsics": {"color": COLOUR_CAMERA.K.tolist(), "depth": DEPTH_CAMERA.K.tolist()},
        "objects": scene.describe(),
    }


class SevenScenesLayout(SynthLayout):
    """Synthetic 7-Scenes raw data (`i2pbench synth --layout 7scenes`): see the module docstring."""

    name = "7scenes"

    seed_code = 0
    write_scene = staticmethod(write_scene)
