"""The generic `prepare` pipeline: scenes -> pairing tasks -> (worker processes) samples -> atomic parts.

For each scene not already done (`DatasetWriter.is_done`), the sequences' frames are cut into
`PairingTask`s; a `TaskRunner` (in this process or in each worker) loads the task's frames, builds the
cloud, pairs images with it and returns finished samples and skip records; the main process writes
them in task order, so the output does not depend on the number of workers. A bad frame is skipped and
recorded in the manifest; under `strict` it stops the scene, which then leaves nothing behind.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Callable, Sequence
from contextlib import ExitStack, closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


from ..executor import ExecutorConfig, map_tasks
from ..geometry import invert, overlap_ratio
from ..sample import Sample, samples_to_rows
from ..store import DatasetWriter, parameters_key, read_manifest
from ..errors import ConfigError, ConversionError
from .base import Converter
from .records import FrameError, FrameSkip
from .cloud import cap_points
from .config import PrepareConfig
from .hooks import Annotator, ContributingFrame
from .loading import LoadedFrame, load_frame
from .pairing import PairingTask
from .rawio import read_bytes

log = logging.getLogger(__name__)


@dataclass
class TaskResult:
    """What one task produced: its samples in frame order, encoded by `samples_to_rows` (so media encoding
    and cloud hashing run in the worker, not in the writing process; the images of a fragment share one
    `CloudRow`, pickled once), and the frames it left out."""

    rows: list[dict[str, Any]]
    skips: list[FrameSkip]
    frames: int


class TaskRunner:
    """Turns pairing tasks into samples (one per process; holds the segmenter once loaded)."""

    def __init__(self, converter: Converter, config: PrepareConfig, annotator: Callable[[], Annotator] | None = None):
        self.converter = converter
        self.config = config
        self.annotate = None if annotator is None else annotator()

    def _skip(self, ref, reason: str, detail: str, path: str | None = None) -> FrameSkip:
        return FrameSkip(ref.scene, ref.sequence, ref.frame, path or ref.path, reason, detail)

    def _source(self, frame: LoadedFrame, anchor: LoadedFrame, info: dict, capped_from: int | None) -> dict[str, Any]:
        root = self.converter.raw_root
        return {
            "raw_files": {role: os.path.relpath(p, root) for role, p in frame.files.items()},
            "pairing": self.config.pairing,
            "anchor_frame": anchor.ref.frame,
            "cloud": {**info, "capped_from": capped_from},
            "resize": frame.resize,
            **({"timestamp": frame.frame.timestamp} if frame.frame.timestamp is not None else {}),
            **frame.frame.extra,
        }

    def __call__(self, task: PairingTask) -> TaskResult:
        samples, skips, sources = self.samples(task)
        return TaskResult(samples_to_rows(samples, self.config.media, sources), skips, len(task.refs))

    def _source_media(self, frame: LoadedFrame) -> dict[str, bytes] | None:
        """The raw file bytes the `source` encoding may store for a frame: those the converter's optional
        `media_sources(ref, frame)` names as decoding to exactly the stored array (never after a resize)."""
        media = self.config.media
        wanted = [c for c in ("image", "depth") if media.of(c) == "source"]
        listed = getattr(self.converter, "media_sources", None)
        if not wanted or listed is None or frame.resize is not None:
            return None
        return {c: read_bytes(path) for c, path in listed(frame.ref, frame.frame).items() if c in wanted}

    def _load(self, task: PairingTask) -> tuple[list[LoadedFrame | None], list[FrameSkip]]:
        """The task's frames, None for each that failed, and a skip record for each failure."""
        loaded: list[LoadedFrame | None] = []
        skips: list[FrameSkip] = []
        for ref in task.refs:
            try:
                loaded.append(load_frame(self.converter, ref, self.config))
            except FrameError as exc:
                loaded.append(None)
                skips.append(self._skip(ref, exc.reason, exc.detail, exc.path))
        return loaded, skips

    def samples(self, task: PairingTask) -> tuple[list[Sample], list[FrameSkip], list[dict[str, bytes] | None]]:
        """The task's samples (annotated when a segmenter is set), skip records, and per sample the raw
        media bytes the `source` encoding stores (see `_source_media`)."""
        cfg, conv = self.config, self.converter
        custom = conv.run_task(task, cfg)
        if custom is not None:
            samples, skips = custom
            if self.annotate is not None:
                frames_of = getattr(conv, "contributing_frames", None)
                samples = [self.annotate(sample, frames_of(sample, cfg) if frames_of else []) for sample in samples]
            return samples, skips, [None] * len(samples)
        loaded, skips = self._load(task)
        valid = [k for k, f in enumerate(loaded) if f is not None]
        anchor = task.anchor if task.anchor is not None else (valid[0] if valid else None)
        images = [k for k in task.images if loaded[k] is not None]
        if anchor is None or loaded[anchor] is None:
            why = f"no frame of {task.name} loaded" if anchor is None else f"the anchor frame of {task.name} did not load"
            skips += [self._skip(task.refs[k], "empty_fragment", why) for k in images]
            return [], skips, []
        frames = [loaded[k] for k in valid]
        anchor_frame = loaded[anchor]
        points, colours, info = conv.build_cloud(frames, valid.index(anchor), cfg)
        cloud_id = f"{conv.name}/{anchor_frame.ref.scene}/{anchor_frame.ref.sequence}/{anchor_frame.ref.frame}"
        n_cloud = len(points)
        points, colours, kept = cap_points(points, colours, cfg.max_points, cloud_id, cfg.seed)
        if len(points) == 0:
            skips += [self._skip(task.refs[k], "empty_fragment", f"no valid depth in {task.name}") for k in images]
            return [], skips, []
        T_world_cloud = anchor_frame.frame.T_world_cam
        T_cloud_world = invert(T_world_cloud)
        fused = set(info.get("fused_frames", []))
        contributing = [
            ContributingFrame(f.ref.frame, f.frame.image, f.frame.depth_m, f.frame.K, T_cloud_world @ f.frame.T_world_cam, f.files)
            for f in frames
            if f.ref.frame in fused
        ]
        samples, sources = [], []
        for k in images:
            frame = loaded[k]
            T = invert(frame.frame.T_world_cam) @ T_world_cloud
            overlap = overlap_ratio(points, T, frame.frame.K, cfg.width, cfg.height, frame.frame.depth_m)
            if overlap < cfg.min_overlap:
                skips.append(self._skip(frame.ref, "low_overlap", f"overlap {overlap:.3f} < {cfg.min_overlap} with {task.name}"))
                continue
            sample = Sample(
                dataset=conv.name,
                scene=frame.ref.scene,
                sequence=frame.ref.sequence,
                frame=frame.ref.frame,
                split=conv.split_of(frame.ref.scene, frame.ref.sequence),
                image=frame.frame.image,
                intrinsics=frame.frame.K,
                points=points,
                colors=colours,
                T_cam_from_cloud=T,
                depth=frame.depth,
                depth_scale=frame.depth_scale,
                overlap=overlap,
                source=self._source(frame, anchor_frame, info, n_cloud if kept is not None else None),
            )
            if self.annotate is not None:
                sample = self.annotate(sample, contributing)
            samples.append(sample)
            sources.append(self._source_media(frame))
        return samples, skips, sources


_WORKER: TaskRunner | None = None


def _init_worker(converter: Converter, config: PrepareConfig, annotator: Callable[[], Annotator] | None, in_worker: bool) -> None:
    """Set up this process's TaskRunner (once per worker, or once in this process for `local`)."""
    global _WORKER
    if in_worker:  # the workers share the cores: OpenCV threads would only contend with each other
        import cv2

        cv2.setNumThreads(1)
    _WORKER = TaskRunner(converter, config, annotator)


def _run_in_worker(task: PairingTask) -> TaskResult:
    from threadpoolctl import threadpool_limits

    # Per-point work is (N,3)@(3,3) products: BLAS threads only contend with the other workers.
    with threadpool_limits(1):
        return _WORKER(task)


@dataclass
class PrepareSummary:
    """Per scene: samples written by split, frames skipped by reason, or that it was already done."""

    dataset_dir: Path
    written: dict[str, Counter] = field(default_factory=dict)
    skipped: dict[str, Counter] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return sum(sum(c.values()) for c in self.written.values())

    def skipped_total(self) -> Counter:
        total = Counter()
        for counts in self.skipped.values():
            total.update(counts)
        return total


def select_scenes(available: Sequence[str], wanted: Sequence[str] | None, raw_root: Path) -> list[str]:
    """The scenes to convert, in discovery order; an unknown name raises ConversionError listing the known ones."""
    if not available:
        raise ConversionError(f"{raw_root}: no scenes found")
    if not wanted:
        return list(available)
    unknown = [s for s in wanted if s not in available]
    if unknown:
        raise ConversionError(f"{raw_root}: scene(s) {unknown} not found; found: {', '.join(available)}")
    return [s for s in available if s in set(wanted)]


def check_parameters(dataset_dir: Path, parameters: dict[str, Any], overwrite: bool) -> None:
    """Refuse to mix samples made with other parameters in one dataset unless `overwrite` is set."""
    manifest = read_manifest(dataset_dir)
    if manifest is None or overwrite:
        return
    key = parameters_key(parameters)
    stale = sorted(s for s, e in manifest.get("scenes", {}).items() if e.get("parameters_key") != key)
    if stale:
        old = manifest.get("parameters", {})
        diff = {k: (old.get(k), parameters.get(k)) for k in sorted(set(old) | set(parameters)) if old.get(k) != parameters.get(k)}
        raise ConversionError(
            f"{dataset_dir}: scene(s) {stale} were prepared with other parameters (old, new): {diff}; "
            "pass --overwrite to replace them or choose another --out"
        )


def prepare(
    converter: Converter,
    out: str | os.PathLike,
    config: PrepareConfig,
    scenes: Sequence[str] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    executor: ExecutorConfig = ExecutorConfig(),
    annotator: Callable[[], Annotator] | None = None,
) -> PrepareSummary:
    """Convert the converter's raw data into `out/<dataset>/`; returns what was written and skipped.

    `annotator` (required when `config.segmenter` is set: `i2pbench.segment.annotator_factory`) makes the
    annotator that fills seg2d/seg3d/edges. The pairing tasks of every scene not done yet run on `executor`
    (`i2pbench.executor`) in task order;
    worker processes are spawned, which imports the calling script again: call this from a script
    under `if __name__ == "__main__":`.
    """
    from tqdm import tqdm

    if (config.segmenter is None) != (annotator is None):
        raise ConfigError(f"segmenter {config.segmenter!r} and annotator {annotator!r}: give both (i2pbench.segment.annotator_factory(name)) or neither")
    parameters = {**config.parameters(), "options": converter.parameters()}
    chosen = select_scenes(converter.discover_scenes(), scenes, converter.raw_root)
    writer = DatasetWriter(out, converter.name, f"i2pbench.datasets:{converter.name}", converter.version, parameters, overwrite, config.media)
    check_parameters(writer.dataset_dir, parameters, overwrite)
    summary = PrepareSummary(writer.dataset_dir)
    todo = []
    for scene in chosen:
        if writer.is_done(scene):
            log.info("%s: already prepared with these parameters; skipped (use --overwrite to redo)", scene)
            summary.reused.append(scene)
        else:
            todo += [t for seq in converter.scene_sequences(scene) for t in converter.make_tasks(converter.frame_refs(scene, seq), config)]
    outcomes = map_tasks(_run_in_worker, todo, executor, setup=_init_worker, setup_args=(converter, config, annotator, executor.executor != "local"), ordered=True)
    remaining = Counter(t.refs[0].scene for t in todo)
    frames = Counter()
    for t in todo:
        frames[t.refs[0].scene] += len(t.refs)
    current = None  # the scene being written (its tasks come in order)
    with closing(outcomes), ExitStack() as scene_stack:
        for outcome in outcomes:
            scene = outcome.item.refs[0].scene
            if current is None:  # the first task of a scene opens it
                current = scene
                sw = scene_stack.enter_context(writer.scene(scene))
                bar = scene_stack.enter_context(tqdm(total=frames[scene], desc=scene, unit="frame", disable=not progress))
                seen: set[tuple] = set()
            result = outcome.result()
            for skip in result.skips:
                if config.strict and skip.bad_input:
                    raise ConversionError(f"--strict: {skip.message()}")
                if (skip.sequence, skip.frame, skip.reason) not in seen:
                    seen.add((skip.sequence, skip.frame, skip.reason))
                    sw.skip(f"{skip.sequence}/{skip.frame}", skip.path, skip.reason, skip.detail)
            sw.add_rows(result.rows)
            bar.update(result.frames)
            bar.set_postfix(samples=sw.count, skipped=len(sw.skipped))
            remaining[scene] -= 1
            if remaining[scene] == 0:  # its last task: commit the scene before any other work
                scene_stack.close()
                current = None
                summary.written[scene] = Counter(sw.splits)
                summary.skipped[scene] = Counter(s["reason"] for s in sw.skipped)
    return summary
