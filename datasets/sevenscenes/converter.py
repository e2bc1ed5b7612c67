"""Microsoft 7-Scenes: `<scene>/{TrainSplit.txt, TestSplit.txt, seq-XX/frame-XXXXXX.{color.png|color.jpg,
depth.png, pose.txt}}`.

Colour and depth are not registered: depth (f = 585, c = (320, 240), mm, 0 and 65535 invalid) is
re-projected into the colour camera (f = 525, same centre, identity extrinsic) with a z-buffer.
Poses are camera-to-world 4x4 text (tabs, CRLF and `e+000` exponents tolerated). Scenes are every
folder holding a split file and `seq-XX` folders; the split of a sequence comes from the split files
(`sequence2` -> `seq-02`).
"""

from __future__ import annotations

import os
import re
from functools import cached_property
from pathlib import Path

import numpy as np

from .download import SOURCE
from i2pbench.convert import ConversionError, Converter, FrameError, FrameRef
from i2pbench.convert.rawio import read_colour, read_depth, read_matrix
from i2pbench.convert.registration import register_depth
from i2pbench.frames import RGBDFrame

K_COLOUR = np.array([[525.0, 0.0, 320.0], [0.0, 525.0, 240.0], [0.0, 0.0, 1.0]])
K_DEPTH = np.array([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]])
INVALID_DEPTH = 65535
SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}
SEQ_DIR = re.compile(r"seq-(\d+)$")
FRAME_FILE = re.compile(r"frame-(\d+)\.(color\.png|color\.jpg|depth\.png|pose\.txt)$")
ROLES = {"color.png": "image", "color.jpg": "image", "depth.png": "depth", "pose.txt": "pose"}


def read_split_file(path: Path) -> list[str]:
    """Sequence folder names listed in a 7-Scenes split file (`sequence2` -> `seq-02`)."""
    names = []
    for line in path.read_text().split():
        match = re.fullmatch(r"sequence(\d+)", line.strip())
        if match is None:
            raise ConversionError(f"{path}: line {line!r} is not of the form 'sequenceN'")
        names.append(f"seq-{int(match.group(1)):02d}")
    return names


class SevenScenes(Converter):
    name = "7scenes"
    scene_letters = {"chess": "C", "fire": "F", "heads": "H", "office": "O", "pumpkin": "P", "redkitchen": "K", "stairs": "S"}
    download = SOURCE
    depth_scale = 1000.0
    layout = "<scene>/{TrainSplit.txt, TestSplit.txt} and <scene>/seq-XX/frame-XXXXXX.{color.png|color.jpg, depth.png, pose.txt}"
    world = "the scene model's frame (7-Scenes' camera-to-world poses)"
    world_is_camera = False

    @cached_property
    def _discovery(self) -> tuple[dict[str, Path], dict[str, str]]:
        """Scene name -> folder, for every folder holding a split file and seq-XX folders; and the
        folders with seq-XX folders but no split file (left out), with why."""
        found: dict[str, Path] = {}
        ignored: dict[str, str] = {}
        for folder, subdirs, files in os.walk(self.raw_root):
            seqs = [d for d in subdirs if SEQ_DIR.match(d)]
            subdirs[:] = sorted(d for d in subdirs if not SEQ_DIR.match(d))  # never walk into sequences
            if not seqs:
                continue
            if not any(f in files for f in SPLIT_FILES.values()):
                if any(FRAME_FILE.match(name) for seq in seqs for name in os.listdir(Path(folder) / seq)):
                    ignored[folder] = f"has seq-XX folders of frames but neither {' nor '.join(SPLIT_FILES.values())}"
                continue
            name = Path(os.path.abspath(folder)).name
            if name in found:
                raise ConversionError(f"two 7-Scenes scenes are named {name!r}: {found[name]} and {folder}")
            found[name] = Path(folder)
        return dict(sorted(found.items())), ignored

    @property
    def scene_dirs(self) -> dict[str, Path]:
        """Scene name -> folder (see `_discovery`)."""
        return self._discovery[0]

    def discover_scenes(self) -> list[str]:
        return list(self.scene_dirs)

    def ignored(self) -> dict[str, str]:
        out = dict(self._discovery[1])
        for scene, folder in self.scene_dirs.items():
            listed = self._splits[scene]
            for sequence in self._sequence_dirs(scene):
                if sequence not in listed:
                    out[str(folder / sequence)] = f"listed in none of {', '.join(SPLIT_FILES.values())}"
        return out

    def _sequence_dirs(self, scene: str) -> list[str]:
        return sorted(d.name for d in self.scene_dirs[scene].iterdir() if d.is_dir() and SEQ_DIR.match(d.name))

    def scene_sequences(self, scene: str) -> list[str]:
        """The scene's seq-XX folders that a split file lists (the others are reported by `ignored`)."""
        return [seq for seq in self._sequence_dirs(scene) if seq in self._splits[scene]]

    @cached_property
    def _splits(self) -> dict[str, dict[str, str]]:
        out = {}
        for scene, folder in self.scene_dirs.items():
            out[scene] = {}
            for split, filename in SPLIT_FILES.items():
                if (folder / filename).exists():
                    out[scene].update({seq: split for seq in read_split_file(folder / filename)})
        return out

    def split_of(self, scene: str, sequence: str) -> str:
        try:
            return self._splits[scene][sequence]
        except KeyError:
            files = ", ".join(str(self.scene_dirs[scene] / f) for f in SPLIT_FILES.values())
            raise ConversionError(f"{self.scene_dirs[scene] / sequence}: sequence is listed in none of {files}") from None

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        folder = self.scene_dirs[scene] / sequence
        frames: dict[int, dict[str, str]] = {}
        for entry in os.scandir(folder):
            match = FRAME_FILE.match(entry.name)
            if match:
                frames.setdefault(int(match.group(1)), {})[ROLES[match.group(2)]] = entry.path
        refs = []
        for frame in sorted(frames):
            files = {"image": str(folder / f"frame-{frame:06d}.color.png"), "depth": str(folder / f"frame-{frame:06d}.depth.png"),
                     "pose": str(folder / f"frame-{frame:06d}.pose.txt")}
            files.update(frames[frame])
            refs.append(FrameRef(scene, sequence, frame, files))
        return refs

    def media_sources(self, ref: FrameRef, frame: RGBDFrame) -> dict[str, str]:
        """Raw files that decode to exactly the frame's arrays (`source` encoding): the colour file; the
        depth is registered to the colour camera, so it is not one."""
        return {"image": ref.files["image"]}

    def load_frame(self, ref: FrameRef) -> RGBDFrame:
        pose = read_matrix(ref.files["pose"])
        image = read_colour(ref.files["image"])
        raw = read_depth(ref.files["depth"])
        if raw.shape != (480, 640):
            raise FrameError("depth_size", ref.files["depth"], f"depth is {raw.shape[1]}x{raw.shape[0]}, 7-Scenes depth is 640x480")
        if image.shape[:2] != (480, 640):
            raise FrameError("image_size", ref.files["image"], f"colour is {image.shape[1]}x{image.shape[0]}, 7-Scenes colour is 640x480")
        depth_m = np.where((raw == 0) | (raw == INVALID_DEPTH), 0.0, raw / self.depth_scale).astype(np.float32)
        registered = register_depth(depth_m, K_DEPTH, K_COLOUR, 640, 480)
        return RGBDFrame(ref.sequence, ref.frame, image, registered, K_COLOUR.copy(), pose, dict(ref.files))
