"""One pairing task -> finished samples: load the task's frames, build the cloud, put it in its stored
frame (`cloudframe`), pair images with it, annotate them, encode them; and the per-process worker state
the executors run tasks with."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry import invert, transform
from ..sample import Sample, samples_to_rows
from .base import Converter
from .cloud import cap_points
from .cloudframe import choose_cloud_frame
from .config import PrepareConfig
from .hooks import Annotator, ContributingFrame
from .loading import LoadedFrame, load_frame
from .overlap import overlap
from .pairing import PairingTask
from .rawio import read_bytes
from .records import FrameError, FrameSkip


@dataclass
class TaskResult:
    """What one task produced: its samples in frame order, encoded by `samples_to_rows` (media encoded and
    clouds hashed; the images of a fragment share one `CloudRow`), and the frames it left out."""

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

    def _source(self, frame: LoadedFrame, anchor: LoadedFrame, info: dict, capped_from: int | None, cloud_frame: dict) -> dict[str, Any]:
        root = self.converter.raw_root
        return {
            "raw_files": {role: os.path.relpath(p, root) for role, p in frame.files.items()},
            "pairing": self.config.pairing,
            "anchor_frame": anchor.ref.frame,
            "cloud": {**info, "capped_from": capped_from},
            "cloud_frame": cloud_frame,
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
        cloud_key = f"{conv.name}/{anchor_frame.ref.scene}/{anchor_frame.ref.sequence}/{anchor_frame.ref.frame}"
        n_cloud = len(points)
        points, colours, kept = cap_points(points, colours, cfg.max_points, cloud_key, cfg.seed)
        if len(points) == 0:
            skips += [self._skip(task.refs[k], "empty_fragment", f"no valid depth in {task.name}") for k in images]
            return [], skips, []
        world = transform(anchor_frame.frame.T_world_cam, points.astype(np.float64))
        frame_of_cloud = choose_cloud_frame(conv.world_is_camera, conv.world, world.mean(axis=0), [loaded[k].frame.T_world_cam for k in images], cloud_key, cfg.seed)
        T_cloud_world = frame_of_cloud.T_cloud_from_world
        points = transform(T_cloud_world, world).astype(np.float32)
        image_frames = sorted(loaded[k].ref.frame for k in images)
        info = {**info, "image_frames": image_frames}
        fused = set(info.get("fused_frames", []))
        paired = set() if cfg.seg3d_own_frame else set(image_frames)
        contributing = [
            ContributingFrame(f.ref.frame, f.frame.image, f.frame.depth_m, f.frame.K, T_cloud_world @ f.frame.T_world_cam, f.files, paired=f.ref.frame in paired)
            for f in frames
            if f.ref.frame in fused
        ]
        samples, sources = [], []
        for k in images:
            frame = loaded[k]
            T = invert(frame.frame.T_world_cam) @ invert(T_cloud_world)
            share = overlap(points, T, frame.frame.K, cfg.width, cfg.height, frame.frame.depth_m)
            if share < cfg.min_overlap:
                skips.append(self._skip(frame.ref, "low_overlap", f"overlap {share:.3f} < {cfg.min_overlap} with {task.name}"))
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
                overlap=share,
                source=self._source(frame, anchor_frame, info, n_cloud if kept is not None else None, frame_of_cloud.source()),
            )
            if self.annotate is not None:
                sample = self.annotate(sample, contributing)
            samples.append(sample)
            sources.append(self._source_media(frame))
        return samples, skips, sources


_WORKER: TaskRunner | None = None


def init_worker(converter: Converter, config: PrepareConfig, annotator: Callable[[], Annotator] | None, workers: int) -> None:
    """Set up this process's TaskRunner (once per worker, or once in this process for `local`, whose
    `workers` is 1). With several workers on one machine each gets its share of the cores for OpenCV's
    threads (one on two cores with two workers), so they do not contend."""
    global _WORKER
    if workers > 1:
        import cv2

        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        cv2.setNumThreads(max(1, cores // workers))
    _WORKER = TaskRunner(converter, config, annotator)


def worker() -> TaskRunner:
    """This process's TaskRunner (`init_worker` ran first)."""
    if _WORKER is None:
        raise RuntimeError("init_worker was not called in this process")
    return _WORKER
