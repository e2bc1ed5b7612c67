"""Fill a sample's `seg2d`, `seg3d` and `edges`: segment its image, fuse the 3D segments from the frames
its cloud was built from, and compute the GT edges under its GT pose.

`prepare --segmenter NAME` calls `make_annotator(NAME)` once per worker and then the annotator once per
sample with the sample's contributing frames (`i2pbench.convert.hooks.ContributingFrame`: frame number,
image and depth on the stored grid, K, `T_cloud_cam`, raw files, and for LiDAR frames the scan's points);
`i2pbench segment` does the same on an existing
dataset. An `Annotator` caches 2D label maps per frame and fused 3D segments per cloud, since a
fragment's frames and cloud are shared by all the images paired with it.
"""

from __future__ import annotations

import functools
import hashlib
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..config import from_mapping
from ..errors import ConfigError
from ..convert.hooks import ContributingFrame
from ..geometry import invert
from ..sample import Sample
from .base import Segmenter, make_segmenter
from .edges import EdgeConfig, compute_edges
from .fusion import FusionConfig, LabelledView, fuse_segments, select_frames


class FrameLike(Protocol):
    """What the annotator reads of a contributing frame (`ContributingFrame` has these; `files`, the raw
    files by role, is optional and only needed by the `masks` and `oracle` segmenters; `sensor_points`, a
    LiDAR frame's own scan in cloud coordinates, is optional too)."""

    frame: int
    image: np.ndarray
    depth_m: np.ndarray | None
    K: np.ndarray
    T_cloud_cam: np.ndarray


class _LRU(OrderedDict):
    """A tiny least-recently-used cache."""

    def __init__(self, capacity: int):
        super().__init__()
        self.capacity = capacity

    def get_or(self, key: Any, make: Callable[[], Any]) -> Any:
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = self[key] = make()
        if len(self) > self.capacity:
            self.popitem(last=False)
        return value


def frame_files(frame: FrameLike) -> Mapping[str, str]:
    """The raw files of a contributing frame by role (empty when the frame does not carry them)."""
    return getattr(frame, "files", None) or {}


def source_files(sample: Sample, raw_root: str | Path | None = None) -> dict[str, str]:
    """The raw files of a sample's own frame by role, from `source["raw_files"]` (paths relative to the
    raw root, as the converters store them, usable only when `raw_root` is given; absolute ones as is)."""
    files = sample.source.get("raw_files")
    if not isinstance(files, dict):
        return {}
    out = {}
    for role, path in files.items():
        if Path(path).is_absolute():
            out[role] = str(path)
        elif raw_root is not None:
            out[role] = str(Path(raw_root) / path)
    return out


def own_view(sample: Sample, raw_root: str | Path | None = None) -> ContributingFrame:
    """The sample's own image (and depth) as the single contributing frame of its cloud."""
    return ContributingFrame(
        int(sample.frame), sample.image, sample.depth_m, np.asarray(sample.intrinsics, float),
        invert(np.asarray(sample.T_cam_from_cloud, float)), source_files(sample, raw_root), paired=True,
    )


@dataclass
class Annotator:
    """Segments samples with one 2D segmenter, fusion settings and edge settings; call it as
    `annotator(sample, contributing_frames)`."""

    segmenter: Segmenter
    fusion: FusionConfig = field(default_factory=FusionConfig)
    edges: EdgeConfig = field(default_factory=EdgeConfig)
    cache_size: int = 64

    def __post_init__(self) -> None:
        self._labels = _LRU(self.cache_size)
        self._clouds = _LRU(4)

    def frame_labels(self, sample: Sample, frame: FrameLike) -> np.ndarray:
        """The 2D label map of a contributing frame's image (cached per sequence, frame and image size)."""
        key = (sample.dataset, sample.scene, sample.sequence, int(frame.frame), frame.image.shape)
        return self._labels.get_or(key, lambda: self.segmenter.segment(frame.image, frame_files(frame)))

    def image_labels(self, sample: Sample, frames: Sequence[FrameLike]) -> np.ndarray:
        """seg2d of the sample's image, computed on the image alone: its frame's cached labels when that
        frame is among the contributing ones with the same image, else the image segmented on its own."""
        own = next((f for f in frames if int(f.frame) == int(sample.frame)), None)
        if own is not None and own.image.shape == sample.image.shape and np.array_equal(own.image, sample.image):
            return self.frame_labels(sample, own)
        return self.segmenter.segment(sample.image, source_files(sample))

    def cloud_segments(self, sample: Sample, frames: Sequence[FrameLike]) -> np.ndarray:
        """seg3d of the sample's cloud, fused from (at most `fusion.max_frames` of) the given frames."""
        chosen = [frames[k] for k in select_frames(len(frames), self.fusion.max_frames)]
        points = np.ascontiguousarray(sample.points)
        key = (
            hashlib.sha1(points.tobytes()).hexdigest(),
            tuple((int(f.frame), np.asarray(f.T_cloud_cam, float).tobytes()) for f in chosen),
        )

        def fuse() -> np.ndarray:
            views = [
                LabelledView(
                    self.frame_labels(sample, f), np.asarray(f.K, float), invert(np.asarray(f.T_cloud_cam, float)), f.depth_m,
                    getattr(f, "sensor_points", None),
                )
                for f in chosen
            ]
            return fuse_segments(points, views, self.fusion)

        return self._clouds.get_or(key, fuse)

    def __call__(self, sample: Sample, frames: Sequence[FrameLike]) -> Sample:
        """Set `sample.seg2d`, `seg3d`, `edges` and `source["segments"]` in place (nothing else changes)
        and return the sample. seg3d is fused from `voting_frames`; with no contributing frames (a
        converter that builds clouds itself and offers no `contributing_frames`), the sample's own image
        (and depth, if any) is the only frame."""
        frames = list(frames) or [own_view(sample)]
        voters, rule = voting_frames(sample, frames)
        seg2d = self.image_labels(sample, frames)
        seg3d = self.cloud_segments(sample, voters)
        edges = compute_edges(seg2d, sample.points, seg3d, sample.T_cam_from_cloud, sample.intrinsics, sample.depth_m, self.edges)
        sample.seg2d, sample.seg3d, sample.edges = seg2d, seg3d, edges
        sample.source["segments"] = {"seg3d_frames": [int(f.frame) for f in voters], "seg3d_voting": rule}
        return sample


def voting_frames(sample: Sample, frames: Sequence[FrameLike]) -> tuple[list[FrameLike], str]:
    """The contributing frames whose 2D labels vote into a sample's 3D segments, and the rule used:

    - `unpaired`: the frames that are no image sample of the cloud (`paired` False), shared by all its
      images, so the cloud (and its seg3d) is stored once;
    - `all`: data prepared with `seg3d_own_frame` marks no frame paired: every frame votes, the image's
      own included (the old behaviour);
    - `other-half`: when every frame is an image of the cloud (stride 1), the frames at the other parity
      of position than the sample's own frame, so no image's labels vote into its own seg3d and a
      fragment's cloud is stored twice (once per half);
    - `own-only`: a cloud made from one frame (`single` pairing) has no other frame; its own votes (the
      honest fallback, recorded so that it can be told apart).
    """
    unpaired = [f for f in frames if not getattr(f, "paired", False)]
    if unpaired:
        return unpaired, "all" if any(int(f.frame) == int(sample.frame) for f in unpaired) else "unpaired"
    own = next((k for k, f in enumerate(frames) if int(f.frame) == int(sample.frame)), None)
    if len(frames) > 1 and own is not None:
        return [f for k, f in enumerate(frames) if k % 2 != own % 2], "other-half"
    return list(frames), "own-only"


def annotator_factory(segmenter: str | None, options: Mapping[str, Any] | None = None) -> Callable[[], Annotator] | None:
    """What `prepare` needs to segment (None for no segmenter): a picklable callable making the annotator
    in each worker process. The segmenter name and options are checked here, before any work."""
    if segmenter is None:
        return None
    make_annotator(segmenter, options)
    return functools.partial(make_annotator, segmenter, options)


def make_annotator(segmenter: str, options: Mapping[str, Any] | None = None) -> Annotator:
    """An Annotator from a segmenter name and options with optional sections `segmenter`, `fusion` and
    `edges` (each a dict of that config's fields; an unknown section or key, or a value of the wrong type,
    raises ValueError / ConfigError naming it)."""
    options = dict(options or {})
    unknown = sorted(set(options) - {"segmenter", "fusion", "edges"})
    if unknown:
        raise ConfigError(f"unknown annotator option section(s) {unknown}; known: ['edges', 'fusion', 'segmenter']")
    fusion = from_mapping(FusionConfig, options.get("fusion"), "fusion options")
    edges = from_mapping(EdgeConfig, options.get("edges"), "edges options")
    return Annotator(make_segmenter(segmenter, options.get("segmenter")), fusion, edges)
