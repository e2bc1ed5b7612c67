"""(Re)segment a prepared dataset in place, one Parquet part at a time (`i2pbench segment`).

Each part is decoded, every sample annotated (`annotate.Annotator`), and the part written again through
the store's `PartWriter` into a temporary folder beside it, then renamed over the old part; right after,
the part's SHA-256 in `manifest.json` is updated (atomically) and the scene's entry records the
segmentation used. An interruption leaves every part either old or new, never partial; a part renamed
just before an interruption has a stale manifest hash, which `validate` reports and a rerun repairs.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from ..convert.records import FrameError
from ..errors import ConversionError, NotFoundError
from ..reader import decode_batch, find_parts, part_metadata
from ..sample import Sample
from ..store import MANIFEST, PartWriter, read_manifest, sha256_file, write_json_atomic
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


def rewrite_part(part: Path, annotate: Callable[[Sample], Sample], extra_metadata: dict[str, Any]) -> int:
    """Annotate every sample of a part and replace the part atomically; returns the sample count."""
    metadata = {**part_metadata(part), **extra_metadata}
    samples = [annotate(s) for s in decode_batch(pq.read_table(part), part)]
    tmpdir = part.parent / f".segment-{part.stem}.tmp"
    shutil.rmtree(tmpdir, ignore_errors=True)
    tmpdir.mkdir()
    writer = PartWriter(tmpdir, metadata, part_bytes=1 << 62)
    try:
        for sample in samples:
            writer.add(sample)
        (written,) = writer.commit()
        os.replace(written, part)
    except BaseException:
        writer.abort()
        raise
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return len(samples)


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
    for part in parts:
        dataset_dir, scene = part.parents[1], part.parent.name
        if dataset_dir not in loaders:
            loaders[dataset_dir] = _raw_frames(dataset_dir, raw)
        raw_frames, reason = loaders[dataset_dir]
        count = rewrite_part(part, lambda s: annotator(s, _frames_of(s, raw_frames, reason, report, raw)), {"segmentation": record})
        report.samples += count
        manifest = read_manifest(dataset_dir)
        entry = (manifest or {}).get("scenes", {}).get(scene)
        if entry is not None:
            entry.setdefault("files", {})[str(part.relative_to(dataset_dir))] = sha256_file(part)
            entry["segmentation"] = record
            write_json_atomic(dataset_dir / MANIFEST, manifest)
        report.parts.append(str(part))
        if progress is not None:
            progress(f"{part}: {count} samples" + ("" if entry is not None else " (no manifest entry: hash not recorded)"))
    report.seconds = time.perf_counter() - started
    return report
