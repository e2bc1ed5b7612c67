"""`oracle`: ground-truth correspondences with controlled noise, for upper bounds and metric checks.

The only built-in method allowed to read the GT (`uses_ground_truth = True`: the runner hands it the
full sample, and every output marks its rows as privileged). Per sample, seeded by the sample id:
1. cloud points visible in the image under the GT pose (`geometry.visible_points`, z-buffered against
   the image's depth) are drawn, at most `max_correspondences` of them;
2. each is projected with the GT pose and the pixel moved by Gaussian noise of `pixel_noise_px`
   (standard deviation per axis);
3. a share `outlier_ratio` of them gets a wrong cloud point instead: a random cloud point at least
   `outlier_min_distance_m` from the true one (so it is an outlier for any IR radius below that).
Its pose is left to the runner (`estimate_pose`), so the oracle also checks the PnP path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from i2pbench.geometry import project, seed_for, transform, visible_points
from i2pbench.method import Method, Prediction
from i2pbench.sample import Sample


@dataclass(frozen=True)
class OracleConfig:
    pixel_noise_px: float = 1.0
    outlier_ratio: float = 0.2
    max_correspondences: int = 2000
    outlier_min_distance_m: float = 0.25
    seed: int = 0

    def __post_init__(self) -> None:
        if self.pixel_noise_px < 0 or not 0 <= self.outlier_ratio <= 1:
            raise ValueError("pixel_noise_px must be >= 0 and outlier_ratio in [0, 1]")
        if self.max_correspondences < 1 or self.outlier_min_distance_m <= 0:
            raise ValueError("max_correspondences must be >= 1 and outlier_min_distance_m > 0")


class Oracle(Method):
    """GT correspondences with seeded pixel noise and a seeded share of wrong points."""

    name = "oracle"
    Config = OracleConfig
    uses_ground_truth = True

    def predict(self, sample: Sample, prior: np.ndarray) -> Prediction:
        cfg: OracleConfig = self.config
        rng = np.random.default_rng(seed_for(sample.sample_id, cfg.seed))
        cam = transform(sample.T_cam_from_cloud, sample.points.astype(np.float64))
        visible = np.flatnonzero(visible_points(cam, sample.intrinsics, sample.width, sample.height, sample.depth_m))
        chosen = rng.permutation(visible)[: cfg.max_correspondences]
        uv, _ = project(cam[chosen], sample.intrinsics)
        pixels = uv + rng.normal(0.0, cfg.pixel_noise_px, uv.shape) if cfg.pixel_noise_px > 0 else uv
        points = sample.points[chosen].copy()
        n_out = int(round(cfg.outlier_ratio * len(chosen)))
        wrong = rng.choice(len(chosen), n_out, replace=False)
        points[wrong] = self._wrong_points(sample.points, points[wrong], rng)
        return Prediction(sample.sample_id, pixels.astype(np.float32), points, scores=np.ones(len(chosen), np.float32))

    def _wrong_points(self, cloud: np.ndarray, true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """For each true point, a random cloud point at least `outlier_min_distance_m` away from it."""
        out = cloud[rng.integers(0, len(cloud), len(true))]
        for _ in range(50):
            close = np.linalg.norm(out - true, axis=1) < self.config.outlier_min_distance_m
            if not close.any():
                return out
            out[close] = cloud[rng.integers(0, len(cloud), int(close.sum()))]
        raise ValueError(f"the cloud has too few points farther than {self.config.outlier_min_distance_m} m from the true ones to make outliers")
