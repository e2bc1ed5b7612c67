"""`hgi2p`: Hg-I2P (An et al., CVPR 2026) as an i2pbench `Method`, built on `matr`.

It declares the `segments` input: a run on data without seg2d / seg3d stops before any work. `fit`
trains MATR's loop on `HG_RECIPE` (the Hg-I2P model, its pairs with regions and GT edges) and can
resume; `FitConfig.init_from` (a fine-tuning cell) starts from that folder's trained `hgi2p` weights
(`Matr.fit`).
`predict` reads the view's image, cloud, colours, intrinsics and seg3d, and the runner's prior; the
query image's 2D segments come from running `segmenter` on the image (timed as `segmentation`, as the
paper runs FastSAM at inference; `segmenter_downscale` sets its working resolution), or from the view's
seg2d when `segmenter` is "". It never reads the depth, the GT pose or the GT edges.
`Prediction.edges` holds the predicted edges (`edges.py`) when the query's 2D segments are the view's
seg2d (same ids as the GT edges, which edge precision needs).
Timings: segmentation, preprocess, backbones, coarse_matching,
mp_mining, he_adapting, fine_matching, hc_pruning (seconds; CUDA synchronised at every boundary).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from i2pbench.method import Prediction, SampleView
from i2pbench.methods.matr.method import Matr
from i2pbench.methods.matr.train import Recipe
from i2pbench.segment import Segmenter, make_segmenter

from .ablation import PAPER_SETUP
from .config import HgI2PConfig
from .data import HgTrainingPairs, collate
from .inference import predict_pair, validation_answer
from .model import HgI2PModel

HG_RECIPE = Recipe(HgI2PModel, HgTrainingPairs, collate, validation_answer)


class HgI2P(Matr):
    """MATR with a heterogeneous graph of 2D and 3D segments: MP-mining, HE-adapting, HC-pruning."""

    name = "hgi2p"
    Config = HgI2PConfig
    inputs = frozenset({"segments"})
    recipe = HG_RECIPE
    paper_setup = PAPER_SETUP  # the paper's ablation switches and settings of a config (reports/ablations.py)

    def __init__(self, config: HgI2PConfig | None = None, device: str = "cpu"):
        super().__init__(config, device)
        self._segmenter: Segmenter | None = None

    def query_segments(self, view: SampleView) -> tuple[np.ndarray, float | None]:
        """The test image's 2D segments and the seconds the segmenter took (None: the view's seg2d)."""
        if not self.config.segmenter:
            if view.seg2d is None:
                raise ValueError(f"{view.sample_id}: hgi2p with segmenter = '' needs the view's seg2d")
            return view.seg2d, None
        if self._segmenter is None:
            options = {"downscale": self.config.segmenter_downscale} if self.config.segmenter_downscale else None
            self._segmenter = make_segmenter(self.config.segmenter, options)
        start = time.perf_counter()
        labels = self._segmenter.segment(np.ascontiguousarray(view.image))
        return labels, time.perf_counter() - start

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        if view.seg3d is None:
            raise ValueError(f"{view.sample_id}: hgi2p needs the cloud's seg3d (run `i2pbench segment` on the data)")
        model = self.ready_model()
        seg2d, seconds = self.query_segments(view)
        answer = predict_pair(model, view.sample_id, view.image, view.points, view.colors, seg2d, view.seg3d, view.intrinsics, prior, torch.device(self.device))
        timings = answer.found.timings if seconds is None else {"segmentation": seconds, **answer.found.timings}
        edges = answer.edges if same_segments(seg2d, view.seg2d) else None
        return Prediction(view.sample_id, answer.found.pixels, answer.found.points, answer.found.scores, timings=timings, edges=edges)


def same_segments(query: np.ndarray, stored: np.ndarray | None) -> bool:
    """Whether the query image's 2D segments are the sample's seg2d (same ids): only then are the
    predicted edges in the ids the GT edges use, so only then does `predict` return them."""
    return stored is not None and np.array_equal(query, stored)
