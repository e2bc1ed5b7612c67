"""The 2D segmenter interface, its name registry, and label-map clean-up shared by all segmenters.

A segmenter turns an RGB image (HxWx3 uint8) into a label map (HxW uint16, 0 = no segment,
1..M = segments). Segmenters that read labels made elsewhere (`masks`, `oracle`) also get the raw
files of the frame the image came from (role -> path, as in a sample's `source["files"]`), which say
where those labels are; they resize what they read to the image by nearest neighbour.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import cv2
import numpy as np
from skimage.segmentation import relabel_sequential

from ..config import from_mapping
from ..plugins import SEGMENTERS

class Segmenter(ABC):
    """Base class: subclasses set `name` and `Config` (a dataclass) and implement `_segment`."""

    name: ClassVar[str]
    Config: ClassVar[type]

    def __init__(self, config: Any = None):
        self.config = self.Config() if config is None else config

    @classmethod
    def from_options(cls, options: dict[str, Any] | None = None) -> "Segmenter":
        """Build from a dict of config fields (unknown key or wrong type -> ConfigError naming it)."""
        return cls(from_mapping(cls.Config, options, f"segmenter {cls.name}"))

    def segment(self, image: np.ndarray, files: Mapping[str, str] | None = None) -> np.ndarray:
        """HxW uint16 label map of `image` (0 = no segment, ids 1..M consecutive)."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"{self.name}: expected an HxWx3 uint8 RGB image, got {image.shape} {image.dtype}")
        labels = self._segment(image, files or {})
        if labels.shape != image.shape[:2]:
            raise ValueError(f"{self.name}: label map is {labels.shape}, image is {image.shape[:2]}")
        return relabel_sequential(labels.astype(np.int64))[0].astype(np.uint16)

    @abstractmethod
    def _segment(self, image: np.ndarray, files: Mapping[str, str]) -> np.ndarray:
        """Labels (any non-negative integers, 0 = none) of the image's pixels."""


def make_segmenter(name: str, options: dict[str, Any] | None = None) -> Segmenter:
    """The segmenter registered under `name`, configured by `options` (strict keys)."""
    return SEGMENTERS.get(name).from_options(options)


def merge_small_regions(labels: np.ndarray, min_area: int, max_regions: int) -> np.ndarray:
    """Merge regions under `min_area` pixels (and then the smallest ones, until at most `max_regions`
    remain) into the neighbour they share the longest border with; 0 stays "no segment" and is never a
    merge target. Returns consecutive labels 1..M."""
    labels = relabel_sequential(labels.astype(np.int64))[0]
    while True:
        n = int(labels.max())
        if n <= 1:
            return labels
        area = np.bincount(labels.ravel(), minlength=n + 1)
        area[0] = np.iinfo(np.int64).max
        small = np.nonzero(area[1:] < min_area)[0] + 1
        if len(small) == 0 and n > max_regions:
            small = np.argsort(area[1:], kind="stable")[: n - max_regions] + 1
        if len(small) == 0:
            return labels
        target = _longest_border_neighbour(labels, n)
        mapping = np.arange(n + 1)
        # Merge only regions whose target is not itself being merged, so every pass is consistent.
        merging = np.zeros(n + 1, bool)
        merging[small] = True
        movable = small[(target[small] > 0) & ~merging[target[small]]]
        if len(movable) == 0:
            movable = small[target[small] > 0][:1]
            if len(movable) == 0:
                return labels
        mapping[movable] = target[movable]
        labels = relabel_sequential(mapping[labels])[0]


def _longest_border_neighbour(labels: np.ndarray, n: int) -> np.ndarray:
    """For each label 1..n, the non-zero label sharing the most 4-connected border pixels (0 if none)."""
    pairs = [
        (labels[:, :-1].ravel(), labels[:, 1:].ravel()),
        (labels[:-1, :].ravel(), labels[1:, :].ravel()),
    ]
    a = np.concatenate([p for q in pairs for p in (q[0], q[1])])
    b = np.concatenate([p for q in pairs for p in (q[1], q[0])])
    keep = (a != b) & (a > 0) & (b > 0)
    a, b = a[keep], b[keep]
    target = np.zeros(n + 1, np.int64)
    if len(a) == 0:
        return target
    code = a * (n + 1) + b
    uniq, counts = np.unique(code, return_counts=True)
    src, dst = uniq // (n + 1), uniq % (n + 1)
    order = np.lexsort((-counts, src))  # by source, longest border first
    first = np.ones(len(order), bool)
    first[1:] = src[order][1:] != src[order][:-1]
    target[src[order][first]] = dst[order][first]
    return target


def resize_labels(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A label map brought to another (height, width) by nearest neighbour."""
    if labels.shape == tuple(shape):
        return labels
    return cv2.resize(labels.astype(np.int32), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
