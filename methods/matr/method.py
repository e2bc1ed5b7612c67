"""`matr`: the 2D3D-MATR-style learned method as an i2pbench `Method`.

`fit` trains on the cell's training samples (which carry depth and GT pose: the GT matches are made
from them) into the workdir and can resume there; `FitConfig.init_from` (a fine-tuning cell) starts
from that folder's trained weights; `load` restores the final model; `predict` reads
ONLY the view's image, points, colours and the pose prior (and its sample id, which seeds the point
subsample): never its depth, segments or intrinsics. The prior only moves the cloud into a camera frame
(`MatrConfig.cloud_frame`): the stored cloud frame is arbitrary, MATR's clouds lie in a camera frame. It returns
correspondences with scores and no pose: the runner estimates the pose by PnP-RANSAC on them. Timings:
preprocess, backbones, coarse_matching, fine_matching (seconds).

`self.device` (default "cpu") picks the torch device of `predict` and `load`; `fit` uses
`FitConfig.device`. A model trained on one device loads on any other.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file

from i2pbench.manifest import sha256_file
from i2pbench.method import FitConfig, Method, Prediction, SampleView

from .checkpoint import MODEL_FILE, load_model_state
from .config import MatrConfig, is_checkpoint_file, training_key
from .inference import correspondences
from .model import MatrModel
from .train import MATR_RECIPE, train
from .weights import load_weights, weights_file


class Matr(Method):
    """Coarse-to-fine 2D-3D matching: patch-to-node with a cross-modal transformer, then pixel-to-point.
    `recipe` names what `fit` trains and `load` builds (a method built on MATR sets its own)."""

    name = "matr"
    Config = MatrConfig
    needs_training = True
    recipe = MATR_RECIPE

    def __init__(self, config: MatrConfig | None = None, device: str = "cpu"):
        super().__init__(config, device)
        self.model: MatrModel | None = None

    def fingerprint(self) -> dict[str, Any]:
        """The torch version, and the hash of the start weights' file when `weights` is set."""
        weights = self.config.weights
        return {"torch": torch.__version__} | ({"weights_sha256": sha256_file(weights_file(weights))} if weights else {})

    def sandbox_reads(self) -> tuple[Path, ...]:
        """The start weights (`MatrConfig.weights`: a checkpoint file, or a weights folder), which `fit` reads
        inside the sandbox."""
        weights = self.config.weights
        if not weights:
            return ()
        path = weights_file(weights)
        return (path if is_checkpoint_file(weights) else path.parent,)

    def fit(self, train_samples, config: FitConfig, workdir: Path) -> None:
        """Train into `workdir` (module docstring): from the fine-tuning cell's model (`init_from`), else
        from `MatrConfig.weights`, else from a fresh initialisation."""
        if config.init_from is not None:
            init = load_file(str(Path(config.init_from) / MODEL_FILE))
        else:
            weights = self.config.weights
            init = load_weights(weights, self.config) if weights and not is_checkpoint_file(weights) else None
        self.model = train(self.config, train_samples, Path(workdir), config.seed, config.device, self.recipe, init)
        self.model.eval()

    def load(self, workdir: Path) -> None:
        model = self.recipe.model(self.config)
        model.load_state_dict(load_model_state(Path(workdir), training_key(self.config), "cpu"))
        self.model = model.to(self.device).eval()

    def ready_model(self) -> MatrModel:
        """The trained model, on `self.device` (moved there on first use)."""
        if self.model is None:
            raise RuntimeError(f"{self.name}: call fit or load before predict")
        if next(self.model.parameters()).device != torch.device(self.device):
            self.model = self.model.to(self.device)
        return self.model

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        found = correspondences(self.ready_model(), view.sample_id, view.image, view.points, view.colors, torch.device(self.device), prior)
        return Prediction(view.sample_id, found.pixels, found.points, found.scores, timings=found.timings)
