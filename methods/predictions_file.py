"""`predictions`: scores a predictions file written by any outside method (e.g. official code dumps).

The file follows the predictions format of `i2pbench.predictions` (sample id, pixels, points, optional
scores, pose and runtime). A test sample the file does not answer is a failed registration with status
`missing`. The file's SHA-256 is part of every job's config hash, so a changed file is never mixed
with results of the old one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from i2pbench.method import Method, MissingPrediction, Prediction, SampleView
from i2pbench.predictions import read_predictions
from i2pbench.store import sha256_file


@dataclass(frozen=True)
class PredictionsFileConfig:
    path: Path  # the predictions Parquet file (a relative path is resolved against the runner's working directory)


class PredictionsFile(Method):
    """Looks each test sample up in a predictions file."""

    name = "predictions"
    Config = PredictionsFileConfig

    def __init__(self, config: PredictionsFileConfig, device: str = "cpu"):
        super().__init__(config, device)
        self._predictions = read_predictions(config.path)

    def sandbox_reads(self) -> tuple[Path, ...]:
        return (self.config.path,)

    def fingerprint(self) -> dict[str, Any]:
        return {"sha256": sha256_file(self.config.path)}

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        found = self._predictions.get(view.sample_id)
        if found is None:
            raise MissingPrediction(f"{self.config.path}: no row for sample {view.sample_id}")
        return found  # as the file states it: correspondences, pose, runtime, stage timings, status and message
