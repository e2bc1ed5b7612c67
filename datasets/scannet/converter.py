"""ScanNet v2 -> I2P samples, from SensReader exports or straight from raw `.sens` files.

A scene is a folder `<scene>/` (RAW itself, or under RAW or RAW/scans) holding either an export
(`color/<i>.jpg` 1296x968, `depth/<i>.png` 640x480 uint16 mm, `pose/<i>.txt` 4x4 camera-to-world,
`intrinsic/{intrinsic,extrinsic}_{color,depth}.txt`) or the raw stream `<scene>.sens` (read by
`datasets.sens`). With both, `source="auto"` takes the export.

Each frame's colour is resized to 640x480 (K scaled, `geometry.resize_image`) and its depth is
registered into that colour grid (`convert.registration.register_depth` with `intrinsic_depth`,
the scaled `intrinsic_color` and T_colour_from_depth = inv(extrinsic_color) @ extrinsic_depth, the
extrinsics being sensor-to-rig, identity in ScanNet's files). Frames whose pose holds -inf/NaN (lost
tracking, common in ScanNet) are skipped and counted as `lost_tracking`: a filter, not bad input, so
`--strict` does not stop on them. A `.sens` file that ends inside a frame keeps the frames before it
and skips that frame as `truncated_file`, the message naming the frame (`--strict` stops).

Splits: ScanNet's official lists `scannetv2_{train,val,test}.txt` (one scene id a line) are read from
`split_dir` when given; scenes in no list, and every scene when `split_dir` is not given, are "test"
(the I2P protocols on ScanNet, e.g. the SC-1..7 scenes of Hg-I2P, only test on it).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from i2pbench.config import check_choice
from .download import SOURCE
from i2pbench.convert import ConversionError, Converter, FrameError, FrameRef
from i2pbench.convert.rawio import read_colour, read_depth, read_matrix
from i2pbench.convert.registration import register_depth
from i2pbench.frames import RGBDFrame
from i2pbench.geometry import invert, resize_image

from . import sens

COLOUR_SIZE = (640, 480)
SPLIT_FILES = {split: f"scannetv2_{split}.txt" for split in ("train", "val", "test")}
SOURCES = ("auto", "export", "sens")


@dataclass(frozen=True)
class ScanNetOptions:
    """source: `auto` (the export when a scene has one, else its .sens), `export` or `sens`.
    split_dir: folder holding scannetv2_{train,val,test}.txt, or None (every scene is "test")."""

    source: str = "auto"
    split_dir: str | None = None

    def __post_init__(self):
        check_choice("scannet option source", self.source, SOURCES)


@dataclass(frozen=True)
class Calibration:
    """Colour and depth intrinsics (3x3) and T_colour_from_depth of a scene."""

    K_colour: np.ndarray
    K_depth: np.ndarray
    T_colour_from_depth: np.ndarray


def has_export(folder: Path) -> bool:
    return all((folder / sub).is_dir() for sub in ("color", "depth", "pose", "intrinsic"))


def sens_file(folder: Path) -> Path:
    return folder / f"{folder.name}.sens"


def read_split_lists(split_dir: str | Path) -> dict[str, str]:
    """scene id -> split from the official list files found in `split_dir` (at least one must exist)."""
    split_dir = Path(split_dir)
    splits: dict[str, str] = {}
    found = False
    for split, name in SPLIT_FILES.items():
        path = split_dir / name
        if path.is_file():
            found = True
            splits.update({line.strip(): split for line in path.read_text().splitlines() if line.strip()})
    if not found:
        raise ConversionError(f"{split_dir}: none of {sorted(SPLIT_FILES.values())} found")
    return splits


def register_to_colour(depth_m: np.ndarray, image: np.ndarray, calib: Calibration) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Colour resized to 640x480 (K scaled) and the depth registered to it: (image, depth_m, K, resize)."""
    h, w = image.shape[:2]
    small, K = resize_image(image, calib.K_colour, *COLOUR_SIZE)
    depth = register_depth(depth_m, calib.K_depth, K, *COLOUR_SIZE, calib.T_colour_from_depth)
    resize = {"from": [w, h], "to": list(COLOUR_SIZE), "K_source": calib.K_colour.tolist()}
    return small, depth, K, resize


class ScanNetConverter(Converter):
    """ScanNet v2 scenes (exports or .sens) as RGB-D sequences; see the module docstring."""

    name = "scannet"
    scene_label = "SC-{n}"
    download = SOURCE
    version = "1"
    depth_scale = 1000.0
    Options = ScanNetOptions

    def _scene_dirs(self) -> dict[str, Path]:
        if has_export(self.raw_root) or sens_file(self.raw_root).is_file():  # RAW is one scene
            return {self.raw_root.name: self.raw_root}
        roots = [self.raw_root, self.raw_root / "scans"]
        found = {}
        for root in roots:
            if not root.is_dir():
                continue
            for folder in sorted(p for p in root.iterdir() if p.is_dir()):
                if has_export(folder) or sens_file(folder).is_file():
                    found.setdefault(folder.name, folder)
        return found

    def discover_scenes(self) -> list[str]:
        scenes = sorted(self._scene_dirs())
        if not scenes:
            raise ConversionError(f"{self.raw_root}: no ScanNet scene (a folder with color/ depth/ pose/ intrinsic/ or <scene>.sens)")
        return scenes

    def scene_dir(self, scene: str) -> Path:
        dirs = self._scene_dirs()
        if scene not in dirs:
            raise ConversionError(f"{self.raw_root}: no ScanNet scene {scene!r}")
        return dirs[scene]

    def source_of(self, scene: str) -> str:
        """`export` or `sens`: where this scene's frames are read from."""
        folder = self.scene_dir(scene)
        wanted = self.options.source
        if wanted == "auto":
            return "export" if has_export(folder) else "sens"
        present = has_export(folder) if wanted == "export" else sens_file(folder).is_file()
        if not present:
            raise ConversionError(f"{folder}: no {wanted} data for scene {scene} (source={wanted})")
        return wanted

    def scene_sequences(self, scene: str) -> list[str]:
        return [self.source_of(scene)]

    def split_of(self, scene: str, sequence: str) -> str:
        if self.options.split_dir is None:
            return "test"
        return _split_lists(self.options.split_dir).get(scene, "test")

    # --- listing ---------------------------------------------------------------------------------
    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        folder = self.scene_dir(scene)
        if sequence == "export":
            frames = sorted(int(p.stem) for p in (folder / "color").glob("*.jpg") if p.stem.isdigit())
            return [
                FrameRef(scene, sequence, i, {
                    "image": str(folder / "color" / f"{i}.jpg"),
                    "depth": str(folder / "depth" / f"{i}.png"),
                    "pose": str(folder / "pose" / f"{i}.txt"),
                })
                for i in frames
            ]
        index = sens_index(sens_file(folder))
        refs = [FrameRef(scene, sequence, e.index, {"sens": str(index.path)}) for e in index.frames]
        if index.error is not None:  # the frame where the file breaks off: skipped (or fatal with --strict)
            refs.append(FrameRef(scene, sequence, len(index.frames), {"sens": str(index.path)}, {"error": index.error}))
        return refs

    # --- loading ---------------------------------------------------------------------------------
    def calibration(self, scene: str, sequence: str) -> Calibration:
        """The scene's intrinsics and depth-to-colour extrinsic (read once per scene)."""
        cache = self.__dict__.setdefault("_calibrations", {})
        if (scene, sequence) not in cache:
            cache[scene, sequence] = self._read_calibration(scene, sequence)
        return cache[scene, sequence]

    def _read_calibration(self, scene: str, sequence: str) -> Calibration:
        folder = self.scene_dir(scene)
        if sequence == "export":
            mats = {name: read_matrix(folder / "intrinsic" / f"{name}.txt") for name in
                    ("intrinsic_color", "intrinsic_depth", "extrinsic_color", "extrinsic_depth")}
        else:
            h = sens_index(sens_file(folder)).header
            mats = {"intrinsic_color": h.intrinsic_color, "intrinsic_depth": h.intrinsic_depth,
                    "extrinsic_color": h.extrinsic_color, "extrinsic_depth": h.extrinsic_depth}
        return Calibration(mats["intrinsic_color"][:3, :3].copy(), mats["intrinsic_depth"][:3, :3].copy(),
                           invert(mats["extrinsic_color"]) @ mats["extrinsic_depth"])

    def load_frame(self, ref: FrameRef) -> RGBDFrame:
        if "error" in ref.info:
            raise FrameError("truncated_file", ref.files["sens"], ref.info["error"])
        if ref.sequence == "export":
            pose = read_matrix(ref.files["pose"])
            if not np.isfinite(pose).all():
                raise FrameError("lost_tracking", ref.files["pose"], "pose has -inf/NaN (lost tracking)")
            image = read_colour(ref.files["image"])
            depth_m = read_depth(ref.files["depth"]).astype(np.float32) / np.float32(self.depth_scale)
            files, extra = dict(ref.files), {}
        else:
            index = sens_index(ref.files["sens"])
            entry = index.frames[ref.frame]
            where = f"frame {ref.frame}"
            if not np.isfinite(entry.camera_to_world).all():
                raise FrameError("lost_tracking", ref.files["sens"], f"{where}: pose has -inf/NaN (lost tracking)")
            pose = entry.camera_to_world
            try:
                frame = sens.read_sens_frame(index, entry)
                image = frame.color()
                depth_m = frame.depth_raw().astype(np.float32) / np.float32(index.header.depth_shift)
            except sens.SensFormatError as exc:
                raise FrameError("unreadable_image", ref.files["sens"], f"{where}: {exc}") from None
            files, extra = {"sens": ref.files["sens"]}, {"sens_frame": ref.frame}
        calib = self.calibration(ref.scene, ref.sequence)
        image, depth_m, K, resize = register_to_colour(depth_m, image, calib)
        return RGBDFrame(ref.sequence, ref.frame, image, depth_m, K, pose, files, extra={"resize": resize, **extra})


def sens_index(path: str | Path) -> sens.SensIndex:
    """The frame table of a .sens file, cached per (path, size, mtime) so each file is listed once."""
    try:
        stat = Path(path).stat()
    except OSError as exc:
        raise ConversionError(f"{path}: {exc}") from None
    return _sens_index(str(path), stat.st_size, stat.st_mtime_ns)


@lru_cache(maxsize=8)
def _sens_index(path: str, size: int, mtime_ns: int) -> sens.SensIndex:
    try:
        return sens.index_sens(path)
    except (OSError, sens.SensFormatError) as exc:
        raise ConversionError(str(exc)) from None


@lru_cache(maxsize=4)
def _split_lists(split_dir: str) -> dict[str, str]:
    return read_split_lists(split_dir)
