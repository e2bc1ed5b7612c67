"""ScanNet v2 -> I2P samples, from SensReader exports or straight from raw `.sens` files.

A scene is a folder `<scene>/` (RAW itself, or under RAW or RAW/scans) holding either an export
(`color/<i>.jpg` 1296x968, `depth/<i>.png` 640x480 uint16 mm, `pose/<i>.txt` 4x4 camera-to-world,
`intrinsic/{intrinsic,extrinsic}_{color,depth}.txt`) or the raw stream `<scene>.sens` (read by
`datasets.sens`). With both, `source="auto"` takes the export.

Each frame's colour is resized to 640x480 (K scaled, `geometry.resize_image`) and its depth is
registered into that colour grid (`convert.registration.register_depth` with `intrinsic_depth`,
the scaled `intrinsic_color` and T_colour_from_depth = inv(extrinsic_color) @ extrinsic_depth, the
extrinsics being sensor-to-rig, identity in ScanNet's files). `intrinsic_color` belongs to the
1296x968 camera, yet public subsets often ship the colour already at 640x480 with that file unchanged:
K is scaled from the size it was calibrated for (a .sens header says it; for an export it is whichever
of 1296x968 and the image read has its centre nearest K's principal point) to the size of the image
actually read; a colour image of another aspect ratio is skipped (`image_size`), a depth image of
another size than its intrinsics' (640x480, or the .sens header's) is skipped (`depth_size`), and a K
whose principal point falls outside the image stops the run naming the file. Frames whose pose holds -inf/NaN (lost
tracking, common in ScanNet) are skipped and counted as `lost_tracking`: a filter, not bad input, so
`--strict` does not stop on them. A `.sens` file that ends inside a frame keeps the frames before it
and skips that frame as `truncated_file`, the message naming the frame (`--strict` stops).

Splits: ScanNet's official lists `scannetv2_{train,val,test}.txt` (one scene id a line) are read from
`split_dir` when given; scenes in no list, and every scene when `split_dir` is not given, are "test"
(the I2P protocols on ScanNet, e.g. the SC-1..7 scenes of Hg-I2P, only test on it).
"""

from __future__ import annotations

import os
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
from i2pbench.geometry import invert, resize_image, resize_intrinsics

from . import sens

COLOUR_SIZE = (640, 480)
NATIVE_COLOUR, NATIVE_DEPTH = (1296, 968), (640, 480)  # what ScanNet's intrinsic files are calibrated for
ASPECT_TOLERANCE = 0.01
EXPORT_DIRS = ("color", "depth", "pose", "intrinsic")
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
    """Colour and depth intrinsics (3x3), T_colour_from_depth of a scene, the image sizes the intrinsics
    are for (colour: the candidates, see the module docstring; depth: the one) and the file they came from."""

    K_colour: np.ndarray
    K_depth: np.ndarray
    T_colour_from_depth: np.ndarray
    colour_sizes: tuple[tuple[int, int], ...]
    depth_size: tuple[int, int]
    source: str

    def colour_K(self, width: int, height: int, path: str) -> np.ndarray:
        """K_colour for a colour image of width x height read from `path`: scaled from the calibrated size
        whose centre is nearest its principal point; FrameError `image_size` for another aspect ratio,
        ConversionError when the principal point falls outside the image."""
        cx, cy = self.K_colour[0, 2], self.K_colour[1, 2]
        cw, ch = min({*self.colour_sizes, (width, height)}, key=lambda size: np.hypot(size[0] / 2 - cx, size[1] / 2 - cy))
        sx, sy = width / cw, height / ch
        if abs(sx / sy - 1) > ASPECT_TOLERANCE:
            raise FrameError("image_size", path, f"colour is {width}x{height}, its intrinsics are for {cw}x{ch} (another aspect ratio)")
        K = resize_intrinsics(self.K_colour, sx, sy)
        if not (-0.5 <= K[0, 2] <= width - 0.5 and -0.5 <= K[1, 2] <= height - 0.5):
            raise ConversionError(f"{self.source}: principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the {width}x{height} colour image {path}")
        return K


def has_export(folder: Path) -> bool:
    return all((folder / sub).is_dir() for sub in EXPORT_DIRS)


def missing_export_dirs(folder: Path) -> list[str]:
    """The sub-folders of a SensReader export that `folder` lacks."""
    return [f"{sub}/" for sub in EXPORT_DIRS if not (folder / sub).is_dir()]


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


def register_to_colour(depth_m: np.ndarray, image: np.ndarray, calib: Calibration, files: dict[str, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Colour resized to 640x480 (K scaled from the image read) and the depth registered to it:
    (image, depth_m, K, resize); FrameError when a size does not fit the calibration."""
    h, w = image.shape[:2]
    if depth_m.shape[::-1] != calib.depth_size:
        raise FrameError("depth_size", files["depth"], f"depth is {depth_m.shape[1]}x{depth_m.shape[0]}, its intrinsics are for {calib.depth_size[0]}x{calib.depth_size[1]}")
    K_read = calib.colour_K(w, h, files["image"])
    small, K = resize_image(image, K_read, *COLOUR_SIZE)
    depth = register_depth(depth_m, calib.K_depth, K, *COLOUR_SIZE, calib.T_colour_from_depth)
    resize = {"from": [w, h], "to": list(COLOUR_SIZE), "K_source": K_read.tolist()}
    return small, depth, K, resize


class ScanNetConverter(Converter):
    """ScanNet v2 scenes (exports or .sens) as RGB-D sequences; see the module docstring."""

    name = "scannet"
    scene_label = "SC-{n}"
    download = SOURCE
    depth_scale = 1000.0
    Options = ScanNetOptions
    layout = "<scene>/ (RAW, or under RAW or RAW/scans) holding color/ depth/ pose/ intrinsic/ (a SensReader export) or <scene>.sens"
    world = "the frame of the scan's reconstruction (ScanNet's camera-to-world poses)"
    world_is_camera = False

    def _discovery(self) -> tuple[dict[str, Path], dict[str, str]]:
        """Scene name -> folder, and the folders holding part of an export (left out, with what they lack)."""
        root = Path(os.path.abspath(self.raw_root))  # `--raw .` names the scene after the folder
        folders = [root] if has_export(root) or sens_file(root).is_file() else [root] + [
            p for base in (root, root / "scans") if base.is_dir() for p in sorted(base.iterdir()) if p.is_dir()
        ]
        found: dict[str, Path] = {}
        ignored: dict[str, str] = {}
        for folder in folders:
            if has_export(folder) or sens_file(folder).is_file():
                found.setdefault(folder.name, folder)
            elif len(missing_export_dirs(folder)) < len(EXPORT_DIRS):
                ignored[str(folder)] = f"an incomplete export: no {' '.join(missing_export_dirs(folder))} (and no {folder.name}.sens)"
        return found, ignored

    def _scene_dirs(self) -> dict[str, Path]:
        return self._discovery()[0]

    def discover_scenes(self) -> list[str]:
        return sorted(self._scene_dirs())

    def ignored(self) -> dict[str, str]:
        return self._discovery()[1]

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
        names = ("intrinsic_color", "intrinsic_depth", "extrinsic_color", "extrinsic_depth")
        if sequence == "export":
            try:
                mats = {name: read_matrix(folder / "intrinsic" / f"{name}.txt") for name in names}
            except FrameError as exc:
                raise ConversionError(f"{exc.path}: {exc.detail or exc.reason}") from None
            colour_sizes, depth_size, source = (NATIVE_COLOUR,), NATIVE_DEPTH, str(folder / "intrinsic" / "intrinsic_color.txt")
        else:
            h = sens_index(sens_file(folder)).header
            mats = {name: getattr(h, name) for name in names}
            colour_sizes, depth_size, source = ((h.color_width, h.color_height),), (h.depth_width, h.depth_height), str(sens_file(folder))
        return Calibration(mats["intrinsic_color"][:3, :3].copy(), mats["intrinsic_depth"][:3, :3].copy(),
                           invert(mats["extrinsic_color"]) @ mats["extrinsic_depth"], colour_sizes, depth_size, source)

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
            where = {"image": ref.files["image"], "depth": ref.files["depth"]}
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
            where = {"image": f"{ref.files['sens']} frame {ref.frame}", "depth": f"{ref.files['sens']} frame {ref.frame}"}
        calib = self.calibration(ref.scene, ref.sequence)
        image, depth_m, K, resize = register_to_colour(depth_m, image, calib, where)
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
