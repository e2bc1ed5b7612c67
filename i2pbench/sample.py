"""The in-memory I2P sample and its conversion to and from Parquet rows."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import imageio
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


def sample_to_row(sample: Sample) -> dict[str, Any]:
    """Encode a sample as a dict of Python/numpy values matching SAMPLE_SCHEMA (before Arrow)."""
    h, w = sample.image.shape[:2]
    for name, array in (("depth", sample.depth), ("seg2d", sample.seg2d)):
        if array is not None and array.shape != (h, w):
            raise ValueError(f"{sample.sample_id}: {name} is {array.shape}, image is {(h, w)}")
    n = len(sample.points)
    if sample.colors.shape != (n, 3):
        raise ValueError(f"{sample.sample_id}: colors {sample.colors.shape} for {n} points")
    if sample.seg3d is not None and len(sample.seg3d) != n:
        raise ValueError(f"{sample.sample_id}: seg3d has {len(sample.seg3d)} ids for {n} points")
    return {
        "sample_id": sample.sample_id,
        "dataset": sample.dataset,
        "scene": sample.scene,
        "sequence": sample.sequence,
        "frame": int(sample.frame),
        "split": sample.split,
        "image": imageio.encode_png(sample.image.astype(np.uint8, copy=False)),
        "image_width": w,
        "image_height": h,
        "depth": None if sample.depth is None else imageio.encode_png(sample.depth.astype(np.uint16)),
        "depth_scale": float(sample.depth_scale),
        "intrinsics": np.asarray(sample.intrinsics, np.float64).reshape(9),
        "points": np.ascontiguousarray(sample.points, np.float32).reshape(-1, 3),
        "colors": np.ascontiguousarray(sample.colors, np.uint8).reshape(-1, 3),
        "T_cam_from_cloud": np.asarray(sample.T_cam_from_cloud, np.float64).reshape(16),
        "overlap": float(sample.overlap),
        "seg2d": None if sample.seg2d is None else imageio.encode_png(sample.seg2d.astype(np.uint16)),
        "seg3d": None if sample.seg3d is None else np.asarray(sample.seg3d, np.int32),
        "edges": None if sample.edges is None else np.asarray(sample.edges, EDGE_DTYPE),
        "source": json.dumps(sample.source, sort_keys=True),
    }
