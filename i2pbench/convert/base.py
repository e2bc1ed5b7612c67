"""The converter interface every dataset module implements, and the registry that finds them by name.

A converter lists a raw dataset cheaply (`discover_scenes`, `scene_sequences`, `frame_refs`) and loads
one frame at a time (`load_frame`), so the pipeline can hand frames to worker processes. Everything
generic (pairing, fusion, resizing, writing, bad-input policy) lives in `i2pbench.convert.pipeline`.

Adding a dataset: a module in `datasets/` with a `Converter` subclass decorated by `@register`;
`get_converter(name)` imports the modules of `i2pbench.datasets` to find it.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..frames import RGBDFrame
from ..config import from_mapping
from .config import PrepareConfig

# Skip reasons that mean bad input (`--strict` stops on them); other reasons are filters.
BAD_INPUT = frozenset(
    {"missing_file", "missing_pose", "nonfinite_pose", "bad_pose", "unreadable_image", "depth_size", "no_depth", "empty_fragment",
     "truncated_file", "corrupt_scan"}
)


class ConversionError(RuntimeError):
    """A conversion cannot go on (bad layout, or a bad frame under `--strict`); the message names the file."""


class FrameError(Exception):
    """A frame cannot be used: `reason` is a short code (see BAD_INPUT), `path` the offending file."""

    def __init__(self, reason: str, path: str | Path | None, detail: str = ""):
        super().__init__(f"{path}: {reason}: {detail}")
        self.reason, self.path, self.detail = reason, None if path is None else str(path), detail

    def __reduce__(self):  # picklable across worker processes despite the three-argument constructor
        return (FrameError, (self.reason, self.path, self.detail))


@dataclass(frozen=True)
class FrameRef:
    """A frame of a sequence as listed, before anything is decoded: `files` maps roles to paths and
    `info` holds what the listing already knows (a pose line, a timestamp)."""

    scene: str
    sequence: str
    frame: int
    files: dict[str, str] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> str | None:
        """The file that names this frame in logs (its colour image when known)."""
        return self.files.get("image") or next(iter(self.files.values()), None)


@dataclass(frozen=True)
class FrameSkip:
    """A frame that was left out, with the reason code and the file to blame."""

    scene: str
    sequence: str
    frame: int
    path: str | None
    reason: str
    detail: str = ""

    @property
    def bad_input(self) -> bool:
        return self.reason in BAD_INPUT

    def message(self) -> str:
        return f"{self.scene}/{self.sequence} frame {self.frame} ({self.path}): {self.reason}: {self.detail}"


@dataclass(frozen=True)
class NoOptions:
    """A converter without dataset-specific options."""


class Converter:
    """Base class of dataset converters. Subclasses set `name`, `depth_scale` (stored depth units per
    metre, the native one so storing is lossless) and optionally `Options` (a frozen dataclass of
    dataset-specific options, strict keys), and implement the five listing/loading methods."""

    name: ClassVar[str]
    version: ClassVar[str] = "1"
    depth_scale: ClassVar[float] = 1000.0
    Options: ClassVar[type] = NoOptions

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
        from .cloud import fuse_depth_frames

        return fuse_depth_frames(frames, anchor, config)

    def make_tasks(self, refs: list[FrameRef], config: PrepareConfig) -> list:
        """The `pairing.PairingTask`s of one sequence; the default follows `config.pairing`. Converters
        whose samples are not depth-frame pairings (KITTI: a LiDAR window centred on each image) override it."""
        from .pairing import make_tasks

        return make_tasks(refs, config)

    def run_task(self, task, config: PrepareConfig) -> tuple[list, list[FrameSkip]] | None:
        """Build a task's samples itself: (samples, FrameSkips), or None (the default) to let the
        pipeline's generic RGB-D pairing do it (load frames, `build_cloud`, pair images)."""
        return None

    def parameters(self) -> dict[str, Any]:
        """Dataset-specific options, as stored with the samples."""
        return asdict(self.options)


_REGISTRY: dict[str, type[Converter]] = {}


def register(cls: type[Converter]) -> type[Converter]:
    """Class decorator: make a converter available to `get_converter` under `cls.name`."""
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"two converters are named {cls.name!r}: {_REGISTRY[cls.name]} and {cls}")
    _REGISTRY[cls.name] = cls
    return cls


def _import_dataset_modules() -> dict[str, str]:
    """Import every module of `i2pbench.datasets` (registering its converters); returns the ones that failed."""
    package = importlib.import_module("i2pbench.datasets")
    failed = {}
    for module in pkgutil.iter_modules(package.__path__):
        try:
            importlib.import_module(f"i2pbench.datasets.{module.name}")
        except ImportError as exc:  # one broken module must not hide the others
            failed[module.name] = str(exc)
    return failed


def available_converters() -> list[str]:
    """Names of every registered converter."""
    _import_dataset_modules()
    return sorted(_REGISTRY)


def get_converter(name: str) -> type[Converter]:
    """The converter class registered as `name`; raises ConversionError listing the known names."""
    failed = _import_dataset_modules()
    if name not in _REGISTRY:
        broken = "".join(f"\n  i2pbench.datasets.{m} failed to import: {e}" for m, e in failed.items())
        raise ConversionError(f"unknown dataset {name!r}; available: {', '.join(sorted(_REGISTRY))}{broken}")
    return _REGISTRY[name]
