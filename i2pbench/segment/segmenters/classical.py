"""Classical 2D segmenters (scikit-image) tuned for SAM-like granularity on 640x480 indoor images:
tens of regions, tiny regions merged into their neighbours, the region count kept in a configured range.

Both work on the image downscaled by `downscale` (labels are brought back to full size by nearest
neighbour), which is 4x cheaper at the default of 2 and loses nothing at this granularity.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np
from skimage.segmentation import felzenszwalb, slic

from ..base import Segmenter, merge_small_regions, resize_labels


def _shrink(image: np.ndarray, downscale: int) -> np.ndarray:
    if downscale == 1:
        return image
    h, w = image.shape[:2]
    return cv2.resize(image, (max(w // downscale, 1), max(h // downscale, 1)), interpolation=cv2.INTER_AREA)


@dataclass(frozen=True)
class CleanupConfig:
    """The fields both segmenters share: the working resolution (`downscale`), the clean-up (`min_area`
    full-resolution pixels, at most `max_regions`) and the retries while fewer than `min_regions` come out."""

    segmenter: ClassVar[str]

    downscale: int = 2
    min_area: int = 600
    min_regions: int = 8
    max_regions: int = 80
    retries: int = 3

    def __post_init__(self) -> None:
        if not 1 <= self.min_regions <= self.max_regions:
            raise ValueError(f"{self.segmenter}: need 1 <= min_regions <= max_regions, got {self.min_regions}, {self.max_regions}")
        if self.downscale < 1:
            raise ValueError(f"{self.segmenter}: downscale must be >= 1, got {self.downscale}")


def _segment_with_retries(
    image: np.ndarray, c: CleanupConfig, run: Callable[[np.ndarray, float], np.ndarray], param: float, divisor: float
) -> np.ndarray:
    """Labels of `run(small_image, param)` after clean-up, at full size; while fewer than `c.min_regions`
    regions come out, `param` is divided by `divisor` and the segmenter re-run (up to `c.retries` times)."""
    small = _shrink(image, c.downscale)
    min_area = max(1, c.min_area // c.downscale**2)
    for _ in range(c.retries + 1):
        labels = merge_small_regions(run(small, param), min_area, c.max_regions)
        if labels.max() >= c.min_regions:
            break
        param /= divisor
    return resize_labels(labels, image.shape[:2])


@dataclass(frozen=True)
class FelzenszwalbConfig(CleanupConfig):
    """`scale`, `sigma`, `min_size` as in skimage's felzenszwalb (at the working resolution); regions under
    `min_area` full-resolution pixels are merged into neighbours and at most `max_regions` kept; when fewer
    than `min_regions` come out, `scale` is halved (up to `retries` times)."""

    segmenter: ClassVar[str] = "felzenszwalb"

    scale: float = 400.0
    sigma: float = 0.8
    min_size: int = 50


class FelzenszwalbSegmenter(Segmenter):
    """Graph-based segmentation (Felzenszwalb and Huttenlocher) with region clean-up."""

    name = "felzenszwalb"
    Config = FelzenszwalbConfig

    def _segment(self, image: np.ndarray, files: Mapping[str, str]) -> np.ndarray:
        c = self.config

        def run(small: np.ndarray, scale: float) -> np.ndarray:
            return felzenszwalb(small, scale=scale, sigma=c.sigma, min_size=c.min_size) + 1

        return _segment_with_retries(image, c, run, c.scale, 2.0)


@dataclass(frozen=True)
class SlicConfig(CleanupConfig):
    """`n_segments`, `compactness`, `sigma`, `min_size_factor` as in skimage's slic (on Lab colour); clean-up
    as for felzenszwalb (`min_area` full-resolution pixels, at most `max_regions`). Fewer than
    `min_regions` happens on fine high-contrast texture, where slic's connectivity step swallows whole
    superpixels; then `min_size_factor` is divided by 5 (up to `retries` times)."""

    segmenter: ClassVar[str] = "slic"

    n_segments: int = 48
    compactness: float = 12.0
    sigma: float = 1.0
    min_size_factor: float = 0.5


class SlicSegmenter(Segmenter):
    """SLIC superpixels with region clean-up."""

    name = "slic"
    Config = SlicConfig

    def _segment(self, image: np.ndarray, files: Mapping[str, str]) -> np.ndarray:
        c = self.config

        def run(small: np.ndarray, min_size_factor: float) -> np.ndarray:
            return slic(small, n_segments=c.n_segments, compactness=c.compactness, sigma=c.sigma, min_size_factor=min_size_factor, start_label=1)

        return _segment_with_retries(image, c, run, c.min_size_factor, 5.0)
