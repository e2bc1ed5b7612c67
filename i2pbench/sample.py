"""The in-memory I2P sample and its encoding into the rows of the sample and cloud tables."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import imageio
from .format import MediaEncoding
from .format import sample_id as make_sample_id

EDGE_DTYPE = np.dtype([("i", np.int32), ("j", np.int32), ("iou", np.float32)])


class ImageDerived:
    """`height`, `width` and `depth_m` derived from `image`, `depth` and `depth_scale` (shared by `Sample`
    and the methods' `SampleView`)."""

    __slots__ = ()

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def depth_m(self) -> np.ndarray | None:
        """Depth in metres as float32 (0 = missing), or None."""
        if self.depth is None:
            return None
        return self.depth.astype(np.float32) / np.float32(self.depth_scale)


@dataclass
class Sample(ImageDerived):
    """One image-to-point-cloud sample, with every column as a typed numpy value.

    `depth` is the raw uint16 map (metres = depth / depth_scale, 0 = missing); use `depth_m`.
    """

    dataset: str
    scene: str
    sequence: str
    frame: int
    split: str
    image: np.ndarray  # HxWx3 uint8 RGB
    intrinsics: np.ndarray  # 3x3 float64
    points: np.ndarray  # Nx3 float32, cloud frame, metres
    colors: np.ndarray  # Nx3 uint8
    T_cam_from_cloud: np.ndarray  # 4x4 float64
    depth: np.ndarray | None = None  # HxW uint16
    depth_scale: float = 1000.0
    overlap: float = float("nan")
    seg2d: np.ndarray | None = None  # HxW uint16, 0 = none
    seg3d: np.ndarray | None = None  # N int32, -1 = none
    edges: np.ndarray | None = None  # structured EDGE_DTYPE
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def sample_id(self) -> str:
        return make_sample_id(self.dataset, self.scene, self.sequence, self.frame)


def edges_array(i, j, iou) -> np.ndarray:
    """A structured edge array from parallel sequences of 2D ids, 3D ids and IoUs."""
    edges = np.empty(len(i), EDGE_DTYPE)
    edges["i"], edges["j"], edges["iou"] = i, j, iou
    return edges


@dataclass(frozen=True)
class CloudRow:
    """A sample's cloud as the cloud table stores it. Its id is a digest of its points, colours and seg3d
    (16 hex digits of their SHA-256), so equal clouds share one id wherever they come from."""

    cloud_id: str
    points: np.ndarray  # Nx3 float32
    colors: np.ndarray  # Nx3 uint8
    seg3d: np.ndarray | None  # N int32

    def __len__(self) -> int:
        return len(self.points)


def cloud_row(sample: Sample) -> CloudRow:
    """The cloud of a sample, checked (one colour and seg3d id per point) and named by its digest."""
    points = np.ascontiguousarray(sample.points, np.float32).reshape(-1, 3)
    colors = np.ascontiguousarray(sample.colors, np.uint8)
    n = len(points)
    if colors.shape != (n, 3):
        raise ValueError(f"{sample.sample_id}: colors {colors.shape} for {n} points")
    seg3d = None if sample.seg3d is None else np.ascontiguousarray(sample.seg3d, np.int32)
    if seg3d is not None and seg3d.shape != (n,):
        raise ValueError(f"{sample.sample_id}: seg3d has {len(seg3d)} ids for {n} points")
    digest = hashlib.sha256(points.tobytes())
    digest.update(colors.tobytes())
    digest.update(b"-" if seg3d is None else seg3d.tobytes())
    return CloudRow(digest.hexdigest()[:16], points, colors, seg3d)


def sample_to_row(
    sample: Sample, media: MediaEncoding, cloud: CloudRow | None = None, sources: dict[str, bytes] | None = None
) -> dict[str, Any]:
    """Encode a sample as a dict of Python/numpy values matching SAMPLE_SCHEMA (before Arrow), with its
    `CloudRow` under the key `cloud` (`cloud` when already built for another sample sharing it). `sources`
    holds raw file bytes by media column for the `source` encoding (see `imageio.encode_media`)."""
    h, w = sample.image.shape[:2]
    for name, array in (("depth", sample.depth), ("seg2d", sample.seg2d)):
        if array is not None and array.shape != (h, w):
            raise ValueError(f"{sample.sample_id}: {name} is {array.shape}, image is {(h, w)}")
    cloud = cloud_row(sample) if cloud is None else cloud
    sources = sources or {}

    def encode(column: str, array: np.ndarray | None, dtype) -> bytes | None:
        if array is None:
            return None
        return imageio.encode_media(np.asarray(array).astype(dtype, copy=False), media.of(column), sources.get(column))

    return {
        "sample_id": sample.sample_id,
        "dataset": sample.dataset,
        "scene": sample.scene,
        "sequence": sample.sequence,
        "frame": int(sample.frame),
        "split": sample.split,
        "image": encode("image", sample.image, np.uint8),
        "image_width": w,
        "image_height": h,
        "depth": encode("depth", sample.depth, np.uint16),
        "depth_scale": float(sample.depth_scale),
        "intrinsics": np.asarray(sample.intrinsics, np.float64).reshape(9),
        "cloud_id": cloud.cloud_id,
        "T_cam_from_cloud": np.asarray(sample.T_cam_from_cloud, np.float64).reshape(16),
        "overlap": float(sample.overlap),
        "seg2d": encode("seg2d", sample.seg2d, np.uint16),
        "edges": None if sample.edges is None else np.asarray(sample.edges, EDGE_DTYPE),
        "source": json.dumps(sample.source, sort_keys=True),
        "cloud": cloud,
    }


def samples_to_rows(samples: Sequence[Sample], media: MediaEncoding, sources: Sequence[dict[str, bytes] | None] | None = None) -> list[dict[str, Any]]:
    """`sample_to_row` for several samples; samples holding the very same cloud arrays (the images of a
    fragment) share one `CloudRow`, built (and hashed) once."""
    clouds: dict[tuple[int, int, int], CloudRow] = {}
    rows = []
    for k, sample in enumerate(samples):
        key = (id(sample.points), id(sample.colors), id(sample.seg3d))
        if key not in clouds:
            clouds[key] = cloud_row(sample)
        rows.append(sample_to_row(sample, media, clouds[key], None if sources is None else sources[k]))
    return rows
