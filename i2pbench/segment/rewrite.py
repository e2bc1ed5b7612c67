"""(Re)segment a prepared dataset in place, scene by scene, one Parquet part at a time (`i2pbench segment`).

Each part is decoded (either format version), every sample annotated (`annotate.Annotator`), and the
scene rewritten by `store.rewrite_scene` in format_version 2 with the part's media encodings: the new
clouds (their seg3d changed) go to new cloud tables first, then each part is renamed over the old one,
and cloud tables nothing refers to any more are removed. Then the scene's SHA-256s in `manifest.json`
are updated (atomically) and its entry records the segmentation used. An interruption leaves every part
either old or new, never partial; hashes left stale by an interruption are reported by `validate` and
repaired by a rerun.

Scenes are the tasks of an executor (`--executor local|process|ray --workers N`): a worker rewrites its
scene's parts, the calling process alone updates the manifests, in scene order, so the files written do
not depend on the executor.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..convert.records import FrameError
from ..errors import ConversionError, NotFoundError
from ..executor import ExecutorConfig, map_tasks
from ..format import PNG_MEDIA
from ..reader import CloudIndex, PartReader, find_parts
from ..sample import Sample
from ..store import MANIFEST, read_manifest, record_rewrite, rewrite_scene, scene_parameters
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

    def add(self, other: SegmentReport) -> None:
        """Count another scene's samples, sources and parts in."""
        self.samples += other.samples
        self.from_raw += other.from_raw
        self.own_view.update(other.own_view)
        self.parts.extend(other.parts)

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


def _raw_frames(dataset_dir: Path, scene: str, raw_root: Path | None, own_frame: bool):
    """A RawFrames loader for a scene (with the parameters it was prepared with), or None (the reason
    is returned second)."""
    if raw_root is None:
        return None, "no --raw given"
    manifest = read_manifest(dataset_dir)
    parameters = scene_parameters(manifest or {}, scene)
    if not parameters:
        return None, f"{dataset_dir / MANIFEST} has no parameters to reload raw frames with"
    try:
        return RawFrames(dataset_dir.name, raw_root, parameters, own_frame), ""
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


@dataclass(frozen=True)
class SceneJob:
    """One scene to segment in place (a task of `segment_dataset`'s executor)."""

    parts: tuple[Path, ...]
    raw_root: Path | None
    record: dict[str, Any]


@dataclass
class SceneResult:
    """What segmenting one scene did: its files afterwards and the counts of its samples."""

    scene_dir: Path
    files: list[Path]
    report: SegmentReport


_ANNOTATOR: Annotator | None = None


def _init_annotator(segmenter: str, options: dict[str, Any] | None) -> None:
    """Make this process's annotator (once per worker)."""
    global _ANNOTATOR
    _ANNOTATOR = make_annotator(segmenter, options)


def segment_scene(job: SceneJob) -> SceneResult:
    """Segment one scene's parts in place with this process's annotator; the manifest is left to the caller."""
    scene_dir = job.parts[0].parent
    report = SegmentReport(job.record["segmenter"])
    raw_frames, reason = _raw_frames(scene_dir.parent, scene_dir.name, job.raw_root, job.record["seg3d_own_frame"])

    def annotate(sample: Sample) -> Sample:
        report.samples += 1
        return _ANNOTATOR(sample, _frames_of(sample, raw_frames, reason, report, job.raw_root))

    files = rewrite_parts(list(job.parts), annotate, {"segmentation": job.record})
    report.parts = [str(p) for p in job.parts]
    return SceneResult(scene_dir, files, report)


def segment_dataset(
    root: str | os.PathLike,
    segmenter: str,
    options: dict[str, Any] | None = None,
    datasets=None,
    raw_root: str | os.PathLike | None = None,
    progress: Callable[[str], None] | None = None,
    own_frame: bool = False,
    executor: ExecutorConfig = ExecutorConfig(),
) -> SegmentReport:
    """Fill seg2d/seg3d/edges of every sample under `root` (see the module docstring). Scenes are the
    tasks of `executor` (each rewrites its own parts; this process updates the manifests, scene by scene
    in order), so the result does not depend on it. `own_frame` lets each image's own labels vote into
    its cloud's 3D segments (see `annotate.voting_frames`)."""
    started = time.perf_counter()
    make_annotator(segmenter, options)  # bad names and options fail here, before any work
    record = {"segmenter": segmenter, "options": options or {}, "seg3d_own_frame": own_frame}
    report = SegmentReport(segmenter)
    parts = find_parts(root, datasets)
    if not parts:
        raise NotFoundError(f"{root}: no parts found")
    raw = None if raw_root is None else Path(raw_root).resolve()
    jobs = [SceneJob(tuple(p for p in parts if p.parent == d), raw, record) for d in sorted({p.parent for p in parts})]
    outcomes = map_tasks(segment_scene, jobs, executor, setup=_init_annotator, setup_args=(segmenter, options), ordered=True)
    with closing(outcomes):
        for outcome in outcomes:
            result = outcome.result()
            recorded = record_rewrite(result.scene_dir.parent, result.scene_dir.name, result.files, {"segmentation": record})
            report.add(result.report)
            if progress is not None:
                progress(f"{result.scene_dir}: {result.report.samples} samples in {len(result.report.parts)} parts" + ("" if recorded else " (no manifest entry: hashes not recorded)"))
    report.seconds = time.perf_counter() - started
    return report
