"""`hgi2p`: Hg-I2P (An et al., CVPR 2026) as an i2pbench `Method`, built on `matr`.

It declares the `segments` input: a run on data without seg2d / seg3d stops before any work. `fit`
trains MATR's loop on `HG_RECIPE` (the Hg-I2P model, its pairs with regions and GT edges) and can
resume; `FitConfig.init_from` (a fine-tuning cell) starts from that folder's trained `hgi2p` weights.
`predict` reads the view's image, cloud, colours, intrinsics and seg3d, and the runner's prior; the
query image's 2D segments come from running `segmenter` on the image (timed as `segmentation`, as the
paper runs FastSAM at inference), or from the view's seg2d when `segmenter` is "". It never reads the
depth, the GT pose or the GT edges. Timings: segmentation, preprocess, backbones, coarse_matching,
mp_mining, he_adapting, fine_matching, hc_pruning (seconds; CUDA synchronised at every boundary).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from i2pbench.method import FitConfig, Prediction, SampleView
from i2pbench.methods.matr.checkpoint import MODEL_FILE
from i2pbench.methods.matr.method import Matr
from i2pbench.methods.matr.train import Recipe, train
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

    def fit(self, train_samples, config: FitConfig, workdir: Path) -> None:
        init = None if config.init_from is None else load_file(str(Path(config.init_from) / MODEL_FILE))
        self.model = train(self.config, train_samples, Path(workdir), config.seed, config.device, self.recipe, init)
        self.model.eval()

    def query_segments(self, view: SampleView) -> tuple[np.ndarray, float | None]:
        """The test image's 2D segments and the seconds the segmenter took (None: the view's seg2d)."""
        if not self.config.segmenter:
            if view.seg2d is None:
                raise ValueError(f"{view.sample_id}: hgi2p with segmenter = '' needs the view's seg2d")
            return view.seg2d, None
        if self._segmenter is None:
            self._segmenter = make_segmenter(self.config.segmenter)
        start = time.perf_counter()
        labels = self._segmenter.segment(np.ascontiguousarray(view.image))
        return labels, time.perf_counter() - start

    def predict_with_edges(self, view: SampleView, prior: np.ndarray) -> tuple[Prediction, np.ndarray]:
        """`predict`'s answer and the predicted edges (an edge array of segment ids, see `edges.py`):
        what a predictions file would carry for edge precision once it can hold them."""
        if view.seg3d is None:
            raise ValueError(f"{view.sample_id}: hgi2p needs the cloud's seg3d (run `i2pbench segment` on the data)")
        model = self.ready_model()
        seg2d, seconds = self.query_segments(view)
        answer = predict_pair(model, view.sample_id, view.image, view.points, view.colors, seg2d, view.seg3d, view.intrinsics, prior, torch.device(self.device))
        timings = answer.found.timings if seconds is None else {"segmentation": seconds, **answer.found.timings}
        prediction = Prediction(view.sample_id, answer.found.pixels, answer.found.points, answer.found.scores, timings=timings)
        return prediction, answer.edges

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        return self.predict_with_edges(view, prior)[0]
