"""`sam` and `mobile_sam`: automatic mask generation with Segment Anything (package `segment-anything`)
or MobileSAM (package `mobile_sam`), from a LOCAL checkpoint file. Nothing is downloaded.

The generated masks are painted largest first, so smaller masks stay on top; pixels no mask covers stay 0;
then regions under `min_area` pixels are merged into neighbours and at most `max_regions` kept, as for
the classical segmenters. Both packages import torchvision; where it is missing (as beside this
project's torch) the adapter says so when it is built.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ConfigError, NotFoundError
from ..base import Segmenter, merge_small_regions


@dataclass(frozen=True)
class SamConfig:
    """`checkpoint`: path of the model weights (required); `model_type`: the registry key of the package
    (`vit_h`, `vit_l`, `vit_b` for SAM; `vit_t` for MobileSAM); `points_per_side`: the prompt grid (the
    Hg-I2P supplement compares 8 and 16); `pred_iou_thresh`, `stability_score_thresh`: mask filters of
    the automatic generator; `device`: torch device; `min_area`, `max_regions`: clean-up of the label
    map as for the classical segmenters."""

    checkpoint: str = ""
    model_type: str = "vit_b"
    points_per_side: int = 16
    pred_iou_thresh: float = 0.86
    stability_score_thresh: float = 0.92
    device: str = "cpu"
    min_area: int = 400
    max_regions: int = 120


def masks_to_labels(masks: list[dict[str, Any]], shape: tuple[int, int]) -> np.ndarray:
    """A label map from automatic-generator masks (dicts with a boolean `segmentation`), largest painted first."""
    labels = np.zeros(shape, np.int64)
    for k, mask in enumerate(sorted(masks, key=lambda m: -int(np.count_nonzero(m["segmentation"]))), start=1):
        labels[np.asarray(mask["segmentation"], bool)] = k
    return labels


class _AutomaticMaskSegmenter(Segmenter):
    """Shared adapter over the two packages' `sam_model_registry` and `SamAutomaticMaskGenerator`."""

    package: str
    pip_name: str

    def __init__(self, config: SamConfig | None = None, model: Any = None):
        super().__init__(config)
        c = self.config
        module = self._import()
        if model is None:
            if not c.checkpoint:
                raise ConfigError(f"{self.name}: set `checkpoint` to a local weights file (nothing is downloaded)")
            if not Path(c.checkpoint).is_file():
                raise NotFoundError(f"{self.name}: checkpoint {c.checkpoint} does not exist")
            if c.model_type not in module.sam_model_registry:
                raise ConfigError(f"{self.name}: model_type {c.model_type!r} unknown; known: {sorted(module.sam_model_registry)}")
            model = module.sam_model_registry[c.model_type](checkpoint=c.checkpoint)
        model.to(device=c.device).eval()
        self.generator = module.SamAutomaticMaskGenerator(
            model,
            points_per_side=c.points_per_side,
            pred_iou_thresh=c.pred_iou_thresh,
            stability_score_thresh=c.stability_score_thresh,
        )

    def _import(self):
        try:
            return importlib.import_module(self.package)
        except ImportError as exc:
            raise ConfigError(f"{self.name}: cannot import {self.package} ({exc}); install it with `pip install {self.pip_name}` (it also needs torchvision)") from exc

    def _segment(self, image: np.ndarray, files: Mapping[str, str]) -> np.ndarray:
        import torch

        with torch.inference_mode():
            masks = self.generator.generate(image)
        labels = masks_to_labels(masks, image.shape[:2])
        return merge_small_regions(labels, self.config.min_area, self.config.max_regions)


class SamSegmenter(_AutomaticMaskSegmenter):
    """Segment Anything (ViT-H/L/B)."""

    name = "sam"
    Config = SamConfig
    package = "segment_anything"
    pip_name = "segment-anything"


@dataclass(frozen=True)
class MobileSamConfig(SamConfig):
    """As SamConfig; MobileSAM's model is `vit_t`."""

    model_type: str = "vit_t"


class MobileSamSegmenter(_AutomaticMaskSegmenter):
    """MobileSAM (TinyViT encoder, SAM's decoder)."""

    name = "mobile_sam"
    Config = MobileSamConfig
    package = "mobile_sam"
    pip_name = "mobile_sam  (not on PyPI: install it from the MobileSAM sources)"
