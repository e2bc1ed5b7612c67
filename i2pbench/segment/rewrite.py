"""(Re)segment a prepared dataset in place, scene by scene, one Parquet part at a time (`i2pbench segment`).

Each part is decoded (either format version), every sample annotated (`annotate.Annotator`), and the
scene rewritten by `store.rewrite_scene` in format_version 2 with the part's media encodings: the new
clouds (their seg3d changed) go to new cloud tables first, then each part is renamed over the old one,
and cloud tables nothing refers to any more are removed. Then the scene's SHA-256s in `manifest.json`
are updated (atomically) and its entry records the segmentation used. An interruption leaves every part
either old or new, never partial; hashes left stale by an interruption are reported by `validate` and
repaired by a rerun.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..convert.records import FrameError
from ..errors import ConversionError, NotFoundError
from ..format import PNG_MEDIA
from ..reader import CloudIndex, PartReader, find_parts
from ..sample import Sample
from ..store import MANIFEST, read_manifest, record_rewrite, rewrite_scene
from .annotate import Annotator, make_annotator, own_view
from .rawframes import RawFrames


@dataclass
class SegmentReport:
    """What `segment_dataset` did: samples per frame source, fall-back reasons, parts and time."""

    segmenter: str
    samples: int = 0
    from_raw: int = 0
    own_view: Counter = field(default_factory=Counter)  # reason -> samples
    parts: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> str:
        lines = [
            f"segmented {self.samples} samples in {len(self.parts)} parts with {self.segmenter} "
            f"({self.seconds:.1f} s, {self.seconds / max(self.samples, 1):.2f} s per sample)",
            f"  3D segments fused from the raw frames recorded in source: {self.from_raw} samples",
        ]
        own = sum(self.own_view.values())
        lines.append(f"  3D segments from the sample's own image+depth only: {own} samples")
        lines += [f"    {n} x {reason}" for reason, n in self.own_view.most_common()]
        return "\n".join(lines)


def _raw_frames(dataset_dir: Path, raw_root: Path | None):
    """A RawFrames loader for the dataset, or None (the reason is returned second)."""
    if raw_root is None:
        return None, "no --raw given"
    manifest = read_manifest(dataset_dir)
    if manifest is None or "parameters" not in manifest:
        return None, f"{dataset_dir / MANIFEST} has no parameters to reload raw frames with"
    try:
        return RawFrames(dataset_dir.name, raw_root, manifest["parameters"]), ""
    except (ConversionError, ValueError, TypeError) as exc:
        return None, f"cannot open {raw_root} as {dataset_dir.name}: {exc}"


def _frames_of(sample: Sample, raw_frames, fallback_reason: str, report: SegmentReport, raw_root: Path | None) -> list:
    if raw_frames is not None:
        try:
            frames = raw_frames.contributing(sample)
            report.from_raw += 1
            return frames
        except (KeyError, FrameError, ConversionError, OSError, ValueError) as exc:
            detail = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            fallback_reason = f"raw frames unavailable: {detail}"
    report.own_view[fallback_reason] += 1
    return [own_view(sample, raw_root)]


def rewrite_parts(parts: list[Path], annotate: Callable[[Sample], Sample], extra_metadata: dict[str, Any]) -> list[Path]:
    """Annotate every sample of some parts of one scene and rewrite them in place (`store.rewrite_scene`);
    returns the scene's files afterwards."""
    clouds = CloudIndex(parts[0].parent)

    def produce(part: Path) -> tuple[list[Sample], dict[str, Any]]:
        opened = PartReader(part, clouds)
        samples = [annotate(s) for s in opened.decode(opened.read_groups(range(opened.num_row_groups)))]
        return samples, {**opened.meta, "media": opened.meta.get("media", PNG_MEDIA.as_dict()), **extra_metadata}

    return rewrite_scene(parts[0].parent, parts, produce)


def segment_dataset(
    root: str | os.PathLike,
    segmenter: str,
    options: dict[str, Any] | None = None,
    datasets=None,
    raw_root: str | os.PathLike | None = None,
    progress: Callable[[str], None] | None = None,
    annotator: Annotator | None = None,
) -> SegmentReport:
    """Fill seg2d/seg3d/edges of every sample under `root` (see the module docstring)."""
    started = time.perf_counter()
    annotator = annotator or make_annotator(segmenter, options)
    record = {"segmenter": segmenter, "options": options or {}}
    report = SegmentReport(segmenter)
    parts = find_parts(root, datasets)
    if not parts:
        raise NotFoundError(f"{root}: no parts found")
    raw = None if raw_root is None else Path(raw_root)
    loaders: dict[Path, tuple] = {}
    for scene_dir in sorted({p.parent for p in parts}):
        dataset_dir, scene = scene_dir.parent, scene_dir.name
        if dataset_dir not in loaders:
            loaders[dataset_dir] = _raw_frames(dataset_dir, raw)
        raw_frames, reason = loaders[dataset_dir]
        counted = report.samples

        def annotate(sample: Sample) -> Sample:
            report.samples += 1
            return annotator(sample, _frames_of(sample, raw_frames, reason, report, raw))

        scene_parts = [p for p in parts if p.parent == scene_dir]
        files = rewrite_parts(scene_parts, annotate, {"segmentation": record})
        recorded = record_rewrite(dataset_dir, scene, files, {"segmentation": record})
        report.parts.extend(str(p) for p in scene_parts)
        if progress is not None:
            progress(f"{scene_dir}: {report.samples - counted} samples in {len(scene_parts)} parts" + ("" if recorded else " (no manifest entry: hashes not recorded)"))
    report.seconds = time.perf_counter() - started
    return report
