"""The converter interface every dataset module implements, and the registry that finds them by name.

A converter lists a raw dataset cheaply (`discover_scenes`, `scene_sequences`, `frame_refs`) and loads
one frame at a time (`load_frame`), so the pipeline can hand frames to worker processes. Everything
generic (pairing, fusion, resizing, writing, bad-input policy) lives in `i2pbench.convert.pipeline`.

Adding a dataset: a module or package in `datasets/` with a `Converter` subclass named after the dataset;
`CONVERTERS.get(name)` finds it (`i2pbench.registry`), and `i2pbench prepare NAME` offers its `Options`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..frames import RGBDFrame
from ..config import from_mapping
from ..errors import ConversionError
from ..plugins import CONVERTERS  # noqa: F401 (re-exported; every registry is defined in `plugins`)
from .cloud import fuse_depth_frames
from .config import PrepareConfig
from .pairing import make_tasks
from .records import FrameRef, FrameSkip

@dataclass(frozen=True)
class NoOptions:
    """A converter without dataset-specific options."""


class Converter:
    """Base class of dataset converters. Subclasses set `name`, `depth_scale` (stored depth units per
    metre, the native one so storing is lossless), `layout` (the raw layout, for errors), `world` and
    `world_is_camera` (their pose frame, see `i2pbench.convert.cloudframe`) and optionally `Options` (a
    frozen dataclass of dataset-specific options, strict keys), and implement the five listing/loading
    methods."""

    name: ClassVar[str]
    version: ClassVar[str] = "2"
    depth_scale: ClassVar[float] = 1000.0
    Options: ClassVar[type] = NoOptions
    download: ClassVar[Any] = None  # where its raw files come from (`i2pbench.download.spec`), for `i2pbench download`
    # How reports label its scenes, as the paper does: fixed short names (7-Scenes letters), or a pattern
    # for numbered scenes with {n} the scene's number (RGB-D v2 scene_03 -> RG-3).
    scene_letters: ClassVar[dict[str, str]] = {}
    scene_label: ClassVar[str] = ""
    layout: ClassVar[str] = ""  # the expected raw layout, for "no scenes found"
    world: ClassVar[str] = "the dataset's pose frame"  # what its camera-to-world poses map into
    world_is_camera: ClassVar[bool] = True  # that frame is one of its cameras: clouds get a random frame (`cloudframe`)

    def __init__(self, raw_root: str | Path, options: dict[str, Any] | None = None):
        self.raw_root = Path(raw_root)
        if not self.raw_root.exists():
            raise ConversionError(f"{self.raw_root}: raw data root does not exist")
        self.options = from_mapping(self.Options, options or {}, f"{self.name} options")

    def discover_scenes(self) -> list[str]:
        """Names of the scenes found under the raw root."""
        raise NotImplementedError

    def scene_sequences(self, scene: str) -> list[str]:
        """Sequences of a scene, in order."""
        raise NotImplementedError

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        """The frames of a sequence in temporal order (cheap: no decoding)."""
        raise NotImplementedError

    def load_frame(self, ref: FrameRef) -> RGBDFrame:
        """Decode one frame: colour, depth registered to the colour grid (metres), K, camera-to-world pose.
        Raises FrameError for anything that makes the frame unusable."""
        raise NotImplementedError

    def split_of(self, scene: str, sequence: str) -> str:
        """The official split (`train`, `val` or `test`) of a sequence."""
        raise NotImplementedError

    def build_cloud(self, frames: list, anchor: int, config: PrepareConfig) -> tuple[np.ndarray, np.ndarray, dict]:
        """The cloud of a window of loaded frames (`pipeline.LoadedFrame`) in the coordinates of
        `frames[anchor]`'s camera: (points Nx3 float32, colours Nx3 uint8, info for `source`).
        The default fuses the frames' depth; converters with another cloud source override it."""
        return fuse_depth_frames(frames, anchor, config)

    def make_tasks(self, refs: list[FrameRef], config: PrepareConfig) -> list:
        """The `pairing.PairingTask`s of one sequence; the default follows `config.pairing`. Converters
        whose samples are not depth-frame pairings (KITTI: a LiDAR window centred on each image) override it."""
        return make_tasks(refs, config)

    def run_task(self, task, config: PrepareConfig) -> tuple[list, list[FrameSkip]] | None:
        """Build a task's samples itself: (samples, FrameSkips), or None (the default) to let the
        pipeline's generic RGB-D pairing do it (load frames, `build_cloud`, pair images)."""
        return None

    def ignored(self) -> dict[str, str]:
        """Folders under the raw root that look like scenes or sequences of the dataset but are left out,
        each with why (`prepare` reports them; call after `discover_scenes`)."""
        return {}

    def hints(self, scene: str) -> list[str]:
        """What may explain a scene that gave no sample (e.g. another option to try), for the error
        `prepare` ends with when it wrote nothing."""
        return []

    def parameters(self) -> dict[str, Any]:
        """Dataset-specific options, as stored with the samples."""
        return asdict(self.options)
