"""One Hg-I2P prediction: image, cloud, colours, segments, K and the pose prior in; correspondences
(HC-pruned unless `pruning` is off), the predicted edges and per-stage seconds out. Shared by the
method's `predict` and the training validation.

Stages: `preprocess` (MATR's, plus the regions and the prior mask), `backbones`, `coarse_matching`,
`mp_mining`, `he_adapting`, `fine_matching`, `hc_pruning` (the region pose and both criteria).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from i2pbench.geometry import seed_for
from i2pbench.methods.matr.inference import Correspondences, run_matching
from i2pbench.methods.matr.train import validation_prior
from i2pbench.sample import EDGE_DTYPE, Sample

from .data import collate, prepare_hg_pair, training_prior
from .edges import predicted_edges
from .model import HgI2PModel
from .pruning import Pruned, prune


@dataclass
class Answer:
    """The kept correspondences (with timings), the predicted edges (segment ids, `edges.py`) and the
    HC-pruning outcome (None when pruning is off or nothing was matched)."""

    found: Correspondences
    edges: np.ndarray
    pruned: Pruned | None = None


def _empty(timings: dict[str, float]) -> Answer:
    return Answer(Correspondences(np.zeros((0, 2), np.float32), np.zeros((0, 3), np.float32), np.zeros(0, np.float32), timings), np.zeros(0, EDGE_DTYPE))


def predict_pair(
    model: HgI2PModel,
    sample_id: str,
    image: np.ndarray,
    points: np.ndarray,
    colors: np.ndarray,
    seg2d: np.ndarray,
    seg3d: np.ndarray,
    K: np.ndarray,
    prior: np.ndarray,
    device: torch.device,
) -> Answer:
    """The model's answer for one pair (module docstring); the point subsample and the RANSAC of
    HC-pruning are seeded by the sample id and the config seed."""
    cfg = model.config
    seed = seed_for(sample_id, cfg.seed)
    start = time.perf_counter()
    pair = prepare_hg_pair(image, points, colors, seg2d, seg3d, K, prior, cfg, np.random.default_rng(seed))
    if pair is None:
        return _empty({"preprocess": time.perf_counter() - start})
    batch = collate([pair]).to(device)
    preprocess = time.perf_counter() - start
    found, matches = run_matching(model, batch, pair, points)
    found.timings = {"preprocess": preprocess, **found.timings}
    regions = pair.regions
    edges = matches.extras["edges"].float().cpu().numpy()
    answer = Answer(found, predicted_edges(edges, regions.ids_2d, regions.ids_3d, cfg.edge_threshold))
    if cfg.pruning and len(found.pixels):
        start = time.perf_counter()
        pixel_ids, point_ids = matches.pixels.cpu().numpy(), matches.points.cpu().numpy()
        answer.pruned = prune(  # in the pair's frame, as the regions and pair.prior are
            found.pixels, pair.points[point_ids], regions.pixel_region[pixel_ids], regions.point_region[point_ids],
            edges, regions.centres_2d, regions.centres_3d, pair.K, pair.prior, cfg, seed,
        )  # fmt: skip
        keep = answer.pruned.keep
        found.pixels, found.points, found.scores = found.pixels[keep], found.points[keep], found.scores[keep]
        found.timings["hc_pruning"] = time.perf_counter() - start
    return answer


def validation_answer(model: HgI2PModel, sample: Sample, device: torch.device) -> Correspondences:
    """The prediction on a held-out training sample (its own segments, a prior seeded by its id:
    MATR's validation prior for `cloud_frame = "prior"`, else a training prior): what the training
    validation scores."""
    cfg = model.config
    if cfg.cloud_frame == "prior":
        prior = validation_prior(sample, cfg)
    else:
        prior = training_prior(sample.T_cam_from_cloud, cfg, np.random.default_rng(seed_for(sample.sample_id, cfg.seed)))
    return predict_pair(model, sample.sample_id, sample.image, sample.points, sample.colors, sample.seg2d, sample.seg3d, sample.intrinsics, prior, device).found
