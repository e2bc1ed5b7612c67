"""Washington RGB-D Scenes v2: `imgs/scene_XX/NNNNN-{color,depth}.png`, `pc/XX.{pose,ply,label}`.

`XX.pose` holds one line per frame, `qw qx qy qz tx ty tz` (scalar first), camera-to-world (frame 0 is
the identity). Colour and depth are registered, K = 570.3/570.3/320/240. Depth: metres = value / 10000,
settled on the real scene_01 frames 0/50/100 (median nearest-neighbour distance between fused frames
4.7/10.2/23.9 mm at /10000, 340-1158 mm at /1000; a scale sweep is lowest between 10000 and 10500).
Split of 2D3D-MATR: scenes 1-8 train, 9-10 val, 11-14 test.

Option `cloud`: `fuse` (fuse the window's depth, the default) or `scene-ply` (crop the scene's
reconstruction `pc/XX.ply` to the frusta of the window's frames, up to `max_depth`, without an
occlusion test, then voxel-downsample it).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from i2pbench.config import check_choice
from .download import SOURCE
from i2pbench.convert import ConversionError, Converter, FrameError, FrameRef
from i2pbench.convert.cloud import in_frustum, voxel_downsample
from i2pbench.convert.config import PrepareConfig
from i2pbench.convert.rawio import parse_numbers, pose_from_quaternion, read_colour, read_depth
from i2pbench.frames import RGBDFrame
from i2pbench.geometry import invert, transform

K = np.array([[570.3, 0.0, 320.0], [0.0, 570.3, 240.0], [0.0, 0.0, 1.0]])
SCENE_DIR = re.compile(r"scene_(\d+)$")
COLOUR_FILE = re.compile(r"(\d+)-color\.png$")
CLOUD_SOURCES = ("fuse", "scene-ply")


def split_of_scene(number: int) -> str:
    """2D3D-MATR's split: scenes 1-8 train, 9-10 val, 11-14 test."""
    if 1 <= number <= 8:
        return "train"
    if number in (9, 10):
        return "val"
    if 11 <= number <= 14:
        return "test"
    raise ConversionError(f"RGB-D Scenes v2 has scenes 1-14, not {number}")


@lru_cache(maxsize=2)
def read_scene_ply(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Points (float64) and colours (uint8) of a scene reconstruction, cached per process."""
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(path)
    if not cloud.has_points():
        raise ConversionError(f"{path}: no points could be read")
    colours = np.round(np.asarray(cloud.colors) * 255).astype(np.uint8) if cloud.has_colors() else np.zeros((len(cloud.points), 3), np.uint8)
    return np.asarray(cloud.points), colours


@dataclass(frozen=True)
class RgbdV2Options:
    """cloud: `fuse` or `scene-ply` (see the module docstring)."""

    cloud: str = "fuse"

    def __post_init__(self):
        check_choice("rgbdv2 option cloud", self.cloud, CLOUD_SOURCES)


class RgbdScenesV2(Converter):
    name = "rgbdv2"
    scene_label = "RG-{n}"
    download = SOURCE
    depth_scale = 10000.0
    Options = RgbdV2Options
    layout = "imgs/scene_XX/NNNNN-{color,depth}.png and pc/XX.pose (optionally pc/XX.ply)"
    world = "the first frame's camera (RGB-D Scenes v2 poses are relative to frame 0)"

    @cached_property
    def folders(self) -> tuple[Path, Path] | None:
        """The `imgs/` and `pc/` folders under the raw root, or None when there are none."""
        for folder, subdirs, _ in os.walk(self.raw_root):
            if "imgs" in subdirs and any(SCENE_DIR.match(d.name) for d in (Path(folder) / "imgs").iterdir()):
                return Path(folder) / "imgs", Path(folder) / "pc"
            subdirs[:] = sorted(d for d in subdirs if not SCENE_DIR.match(d))
        return None

    def discover_scenes(self) -> list[str]:
        if self.folders is None:
            return []
        imgs, _ = self.folders
        return sorted(d.name for d in imgs.iterdir() if d.is_dir() and SCENE_DIR.match(d.name))

    def scene_sequences(self, scene: str) -> list[str]:
        return [scene]

    def split_of(self, scene: str, sequence: str) -> str:
        return split_of_scene(int(SCENE_DIR.match(scene).group(1)))

    def pc_file(self, scene: str, suffix: str) -> Path:
        return self.folders[1] / f"{int(SCENE_DIR.match(scene).group(1)):02d}.{suffix}"

    def _poses(self, scene: str) -> list[list[float]]:
        path = self.pc_file(scene, "pose")
        if not path.exists():
            return []
        return [parse_numbers(line, path).tolist() for line in path.read_text().splitlines() if line.strip()]

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        folder = self.folders[0] / scene
        poses = self._poses(scene)
        refs = []
        for frame in sorted(int(m.group(1)) for m in map(COLOUR_FILE.match, os.listdir(folder)) if m):
            files = {"image": str(folder / f"{frame:05d}-color.png"), "depth": str(folder / f"{frame:05d}-depth.png"),
                     "pose": str(self.pc_file(scene, "pose"))}
            refs.append(FrameRef(scene, sequence, frame, files, {"pose": poses[frame] if frame < len(poses) else None}))
        return refs

    def media_sources(self, ref: FrameRef, frame: RGBDFrame) -> dict[str, str]:
        """Raw files that decode to exactly the frame's arrays (`source` encoding): colour and depth."""
        return {"image": ref.files["image"], "depth": ref.files["depth"]}

    def load_frame(self, ref: FrameRef) -> RGBDFrame:
        pose = ref.info["pose"]
        if pose is None:
            raise FrameError("missing_pose", ref.files["pose"], f"no line {ref.frame + 1} for frame {ref.frame}")
        if len(pose) != 7:
            raise FrameError("bad_pose", ref.files["pose"], f"line {ref.frame + 1} has {len(pose)} values, expected 7 (qw qx qy qz tx ty tz)")
        T = pose_from_quaternion(np.array(pose[4:]), np.array(pose[:4]), scalar_first=True)
        image = read_colour(ref.files["image"])
        depth_m = (read_depth(ref.files["depth"]) / self.depth_scale).astype(np.float32)
        return RGBDFrame(ref.sequence, ref.frame, image, depth_m, K.copy(), T, dict(ref.files))

    def build_cloud(self, frames: list, anchor: int, config: PrepareConfig) -> tuple[np.ndarray, np.ndarray, dict]:
        if self.options.cloud == "fuse":
            return super().build_cloud(frames, anchor, config)
        path = self.pc_file(frames[anchor].ref.scene, "ply")
        if not path.exists():
            raise ConversionError(f"{path}: --cloud scene-ply needs the scene reconstruction, which is missing")
        world, colours = read_scene_ply(str(path))
        keep = np.zeros(len(world), bool)
        for frame in frames:
            cam = transform(invert(frame.frame.T_world_cam), world)
            keep |= in_frustum(cam, frame.frame.K, config.width, config.height, config.max_depth)
        points = transform(invert(frames[anchor].frame.T_world_cam), world[keep]).astype(np.float32)
        points, colours = voxel_downsample(points, colours[keep], config.voxel)
        info = {"fused_frames": [f.ref.frame for f in frames], "scene_ply": os.path.relpath(path, self.raw_root), "ply_points_in_frusta": int(keep.sum())}
        return points, colours, info
