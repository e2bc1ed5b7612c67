"""Segmenters that read label maps made elsewhere: `masks` (precomputed label PNGs next to the raw
frames) and `oracle` (the per-pixel object ids `i2pbench synth` renders, for tests and upper bounds).

Both find their file from the frame's raw files (role -> path), read a single-channel 8/16-bit label map
(0 = no segment) in the raw image's grid and bring it to the stored image: resized by nearest neighbour
when the aspect ratio is the same (the converters resize), else centre-cropped/padded as
`geometry.crop_pad` does (KITTI).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import ConfigError, NotFoundError
from ...geometry import crop_pad
from ...imageio import read_gray16
from ...synth.oracle import read_oracle
from ..base import Segmenter, resize_labels


def _role_path(name: str, files: Mapping[str, str], role: str) -> Path:
    if role not in files:
        raise ConfigError(f"{name}: the frame carries no '{role}' file (it has {sorted(files)}); this segmenter needs the raw files (for a prepared dataset: i2pbench segment --raw ROOT)")
    return Path(files[role])


def fit_labels(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A raw-grid label map on the stored grid (see the module docstring)."""
    h, w = labels.shape
    if abs(w * shape[0] - h * shape[1]) <= max(w, h) // 100:
        return resize_labels(labels, shape)
    return crop_pad(labels, np.eye(3), shape[1], shape[0])[0]


def _read_labels(name: str, path: Path, shape: tuple[int, int]) -> np.ndarray:
    if not path.is_file():
        raise NotFoundError(f"{name}: label file {path} does not exist")
    return fit_labels(read_gray16(path), shape)


@dataclass(frozen=True)
class MasksConfig:
    """Where the label PNG of a frame is: `pattern` formatted with `{dir}` (the folder of the frame's `role`
    file), `{name}` (its file name) and `{stem}` (its name without the last suffix). The default reads
    `<frame folder>/masks/<stem>.png`, e.g. `seq-01/masks/frame-000000.color.png` for 7-Scenes'
    `seq-01/frame-000000.color.png`, or `scene_01/masks/00000-color.png` for RGB-D Scenes v2."""

    pattern: str = "{dir}/masks/{stem}.png"
    role: str = "image"


class MasksSegmenter(Segmenter):
    """Precomputed label PNGs (e.g. SAM or FastSAM output saved per frame)."""

    name = "masks"
    Config = MasksConfig

    def label_path(self, files: Mapping[str, str]) -> Path:
        """The label file of a frame with these raw files."""
        source = _role_path(self.name, files, self.config.role)
        return Path(self.config.pattern.format(dir=source.parent, name=source.name, stem=source.stem))

    def _segment(self, image: np.ndarray, files: Mapping[str, str]) -> np.ndarray:
        return _read_labels(self.name, self.label_path(files), image.shape[:2])


@dataclass(frozen=True)
class OracleConfig:
    """`role`: the raw-file role of the image whose synth object ids are read
    (`i2pbench.synth.read_oracle`: `RAWDIR/oracle/<rel>.objects.png`, 0 = nothing hit)."""

    role: str = "image"


class OracleSegmenter(Segmenter):
    """The renderer's object ids as segments (synth data only)."""

    name = "oracle"
    Config = OracleConfig

    def _segment(self, image: np.ndarray, files: Mapping[str, str]) -> np.ndarray:
        return fit_labels(read_oracle(_role_path(self.name, files, self.config.role)), image.shape[:2])
