"""Contributing frames of an already prepared sample, reloaded from the raw files its `source` records.

The RGB-D converters store, per sample, the raw files of its image (`source["raw_files"]`, relative to
the raw root), the frames fused into its cloud (`source["cloud"]["fused_frames"]`) and the cloud's anchor
frame (`source["anchor_frame"]`). With the raw root and the dataset's manifest parameters, the same
converter reloads those frames exactly as `prepare` did (resize, depth registration), so `i2pbench
segment` fuses the same frames. A converter that builds clouds itself provides
`contributing_frames(sample, config)` (KITTI: one frame per fused scan), which `prepare` calls too.
Anything missing means the caller falls back to the sample's own view.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import fields
from pathlib import Path
from typing import Any

from ..convert.base import CONVERTERS
from ..convert.cloudframe import recorded_frame
from ..convert.config import PrepareConfig
from ..convert.hooks import ContributingFrame
from ..convert.loading import load_frame
from ..geometry import invert
from ..sample import Sample


class RawFrames:
    """Loads the contributing frames of samples of one dataset from its raw root."""

    def __init__(self, dataset: str, raw_root: str | Path, parameters: dict[str, Any], own_frame: bool = False, capacity: int = 64):
        known = {f.name for f in fields(PrepareConfig)}
        self.config = PrepareConfig(**{**{k: v for k, v in parameters.items() if k in known}, "seg3d_own_frame": own_frame})
        self.converter = CONVERTERS.get(dataset)(raw_root, parameters.get("options") or {})
        self._refs: dict[tuple[str, str], dict] = {}
        self._loaded: OrderedDict = OrderedDict()
        self.capacity = capacity

    def _ref(self, scene: str, sequence: str, frame: int):
        if (scene, sequence) not in self._refs:
            self._refs[scene, sequence] = {r.frame: r for r in self.converter.frame_refs(scene, sequence)}
        ref = self._refs[scene, sequence].get(frame)
        if ref is None:
            raise KeyError(f"frame {frame} of {scene}/{sequence} is not in the raw data")
        return ref

    def _load(self, scene: str, sequence: str, frame: int):
        key = (scene, sequence, frame)
        if key not in self._loaded:
            self._loaded[key] = load_frame(self.converter, self._ref(scene, sequence, frame), self.config)
            if len(self._loaded) > self.capacity:
                self._loaded.popitem(last=False)
        self._loaded.move_to_end(key)
        return self._loaded[key]

    def contributing(self, sample: Sample) -> list[ContributingFrame]:
        """The sample's contributing frames, posed in its cloud's frame (`source["cloud_frame"]`, or the
        anchor camera for data prepared before it was recorded) and marked `paired` as `prepare` marks
        them (`source["cloud"]["image_frames"]`; the sample's own frame when not recorded); raises
        KeyError/FrameError/ConversionError naming what is missing."""
        custom = getattr(self.converter, "contributing_frames", None)
        if custom is not None:
            return custom(sample, self.config)
        cloud = sample.source.get("cloud") or {}
        fused, anchor = cloud.get("fused_frames"), sample.source.get("anchor_frame")
        if not fused or anchor is None:
            raise KeyError("source records no cloud.fused_frames / anchor_frame (a converter that builds clouds itself)")
        T_cloud_world = recorded_frame(sample.source)
        if T_cloud_world is None:
            T_cloud_world = invert(self._load(sample.scene, sample.sequence, int(anchor)).frame.T_world_cam)
        paired = set() if self.config.seg3d_own_frame else {int(f) for f in cloud.get("image_frames", [sample.frame])}
        out = []
        for number in fused:
            loaded = self._load(sample.scene, sample.sequence, int(number))
            f = loaded.frame
            out.append(ContributingFrame(int(number), f.image, f.depth_m, f.K, T_cloud_world @ f.T_world_cam, loaded.files, paired=int(number) in paired))
        return out
