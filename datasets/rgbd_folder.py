"""Plain RGB-D capture folders (self-collected data, e.g. a RealSense D415) -> I2P samples.

A capture is a folder (RAW itself, or each sub-folder of RAW that has `color/`) holding:
- `color/<stem>.{png,jpg}` and `depth/<stem>.png` (16-bit, metres = value / `depth_scale`, 0 = missing,
  registered to the colour image), paired by file stem;
- poses, camera-to-world, either as a TUM-style trajectory `trajectory.txt` / `groundtruth.txt`
  (`timestamp tx ty tz qx qy qz qw`, quaternion scalar last, `#` comments), matched to the frame whose
  stem, read as a number, is nearest within `pose_tolerance` (stems may be timestamps or frame
  numbers), or one 4x4 text file a frame `pose/<stem>.txt`;
- intrinsics as an Open3D camera JSON `intrinsic.json` (`width`, `height`, `intrinsic_matrix`: 9
  numbers, column-major) or a 3x3 text file `intrinsic.txt` / `K.txt`.
A capture without poses has every pose set to the identity and needs `--pairing single` (the cloud is
each image's own depth, GT = identity; a protocol must perturb the prior). Every capture gets the split
`split` (default "test").
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from i2pbench.config import ConfigError, check_choice
from i2pbench.convert import ConversionError, Converter, FrameError, FrameRef
from i2pbench.convert.rawio import pose_from_quaternion, read_colour, read_depth, read_matrix
from i2pbench.format import SPLITS
from i2pbench.frames import RGBDFrame

from .tum.converter import nearest, read_groundtruth

TRAJECTORY_FILES = ("trajectory.txt", "groundtruth.txt")
INTRINSIC_FILES = ("intrinsic.json", "intrinsic.txt", "K.txt")
COLOUR_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class RGBDFolderOptions:
    """depth_scale: depth PNG units per metre (1000 = millimetres, RealSense's default).
    pose_tolerance: largest gap between a frame's stem and its trajectory timestamp.
    split: the split of every capture."""

    depth_scale: float = 1000.0
    pose_tolerance: float = 0.02
    split: str = "test"

    def __post_init__(self):
        if not self.depth_scale > 0:
            raise ConfigError(f"rgbd-folder option depth_scale must be positive, got {self.depth_scale}")
        check_choice("rgbd-folder option split", self.split, SPLITS)


def read_intrinsics(folder: Path) -> np.ndarray:
    """3x3 K from `intrinsic.json` (Open3D PinholeCameraIntrinsic) or a 3x3 text file."""
    for name in INTRINSIC_FILES:
        path = folder / name
        if not path.is_file():
            continue
        if path.suffix == ".json":
            try:
                data = json.loads(path.read_text())
                K = np.asarray(data["intrinsic_matrix"], np.float64).reshape(3, 3).T  # stored column-major
            except (ValueError, KeyError, TypeError) as exc:
                raise ConversionError(f"{path}: not an Open3D camera intrinsic JSON ({exc})") from None
        else:
            try:
                K = read_matrix(path, (3, 3))
            except FrameError as exc:
                raise ConversionError(str(exc)) from None
        if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1])):
            raise ConversionError(f"{path}: not a pinhole intrinsic matrix: {K.tolist()}")
        return K
    raise ConversionError(f"{folder}: no intrinsics (one of {', '.join(INTRINSIC_FILES)})")


def read_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Sorted timestamps (N,) and camera-to-world poses (N,4,4) of a TUM-style trajectory file."""
    stamps, rows = read_groundtruth(path)
    if len(stamps) == 0:
        raise ConversionError(f"{path}: no poses")
    order = np.argsort(stamps, kind="stable")
    poses = np.stack([pose_from_quaternion(r[:3], r[3:], scalar_first=False) for r in rows[order]])
    return stamps[order], poses


class RGBDFolderConverter(Converter):
    """Self-collected RGB-D folders; see the module docstring."""

    name = "rgbd-folder"
    scene_label = "SE-{n}"
    Options = RGBDFolderOptions
    layout = "RAW (or each sub-folder of RAW) holding color/<stem>.{png,jpg}, depth/<stem>.png and intrinsic.json, intrinsic.txt or K.txt"
    world = "the frame of the capture's poses (identity poses when it has none)"

    def __init__(self, raw_root, options=None):
        super().__init__(raw_root, options)
        self.depth_scale = float(self.options.depth_scale)  # stored losslessly in the native unit

    def _captures(self) -> dict[str, Path]:
        root = Path(os.path.abspath(self.raw_root))  # `--raw .` names the capture after the folder, not ''
        if (root / "color").is_dir():
            return {root.name: root}
        return {p.name: p for p in sorted(root.iterdir()) if (p / "color").is_dir()}

    def discover_scenes(self) -> list[str]:
        return sorted(self._captures())

    def capture_dir(self, scene: str) -> Path:
        captures = self._captures()
        if scene not in captures:
            raise ConversionError(f"{self.raw_root}: no capture {scene!r}")
        return captures[scene]

    def scene_sequences(self, scene: str) -> list[str]:
        return ["rgbd"]

    def split_of(self, scene: str, sequence: str) -> str:
        return self.options.split

    def pose_source(self, scene: str) -> str:
        """`trajectory`, `files` or `none`."""
        folder = self.capture_dir(scene)
        if any((folder / name).is_file() for name in TRAJECTORY_FILES):
            return "trajectory"
        return "files" if (folder / "pose").is_dir() else "none"

    def make_tasks(self, refs: list[FrameRef], config):
        """The pipeline's pairing tasks; a capture without poses only allows `single` pairing."""
        if refs and config.pairing != "single" and refs[0].info["pose_source"] == "none":
            raise ConversionError(
                f"{self.capture_dir(refs[0].scene)}: no poses (trajectory.txt, groundtruth.txt or pose/); "
                "fusing fragments needs them: use --pairing single (each image with its own depth, GT = identity)"
            )
        return super().make_tasks(refs, config)

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        folder = self.capture_dir(scene)
        colours = {p.stem: p for p in (folder / "color").iterdir() if p.suffix.lower() in COLOUR_SUFFIXES}
        try:
            stems = sorted(colours, key=float)
        except ValueError:
            stems = sorted(colours)
        source = self.pose_source(scene)
        if source == "trajectory":
            traj = next(folder / n for n in TRAJECTORY_FILES if (folder / n).is_file())
            stamps, poses = read_trajectory(traj)
            try:
                matches = nearest(np.array([float(stem) for stem in stems]), stamps, self.options.pose_tolerance)
            except ValueError:
                raise ConversionError(f"{folder / 'color'}: file stems must be numbers (timestamps or frame numbers) to match {traj}") from None
        refs = []
        for k, stem in enumerate(stems):
            files = {"image": str(colours[stem]), "depth": str(folder / "depth" / f"{stem}.png")}
            info = {"pose_source": source}
            if source == "files":
                files["pose"] = str(folder / "pose" / f"{stem}.txt")
            elif source == "trajectory":
                files["pose"] = str(traj)
                info["pose"] = None if matches[k] < 0 else poses[matches[k]].tolist()
            refs.append(FrameRef(scene, sequence, int(stem) if stem.isdigit() else k, files, info))
        return refs

    def media_sources(self, ref: FrameRef, frame: RGBDFrame) -> dict[str, str]:
        """Raw files that decode to exactly the frame's arrays (`source` encoding): colour and depth."""
        return {"image": ref.files["image"], "depth": ref.files["depth"]}

    def load_frame(self, ref: FrameRef) -> RGBDFrame:
        source = ref.info["pose_source"]
        if source == "trajectory":
            if ref.info["pose"] is None:
                raise FrameError("missing_pose", ref.files["pose"], f"no trajectory pose within {self.options.pose_tolerance} of {Path(ref.files['image']).stem}")
            pose = np.array(ref.info["pose"])
        elif source == "files":
            pose = read_matrix(ref.files["pose"])
        else:
            pose = np.eye(4)
        image = read_colour(ref.files["image"])
        depth_m = read_depth(ref.files["depth"]).astype(np.float32) / np.float32(self.depth_scale)
        K = _intrinsics(self, ref.scene)
        return RGBDFrame(ref.sequence, ref.frame, image, depth_m, K, pose, dict(ref.files), extra={"pose_source": source})


def _intrinsics(converter: RGBDFolderConverter, scene: str) -> np.ndarray:
    cache = converter.__dict__.setdefault("_intrinsics", {})
    if scene not in cache:
        cache[scene] = read_intrinsics(converter.capture_dir(scene))
    return cache[scene]
