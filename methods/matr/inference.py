"""One prediction: image, cloud and colours in, correspondences (stored-image pixels, cloud points,
scores) and per-stage seconds out. Shared by the method's `predict` and the training validation."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from i2pbench.geometry import seed_for

from .data import MatrBatch, PreparedPair, collate, prepare_pair
from .model import Matches, MatrModel, pixel_coordinates


@dataclass
class Correspondences:
    """pixels (N, 2) float32 (u, v) in the stored image, points (N, 3) float32 cloud-frame rows of the
    input cloud, scores (N,) float32 cosine similarities, timings in seconds per stage."""

    pixels: np.ndarray
    points: np.ndarray
    scores: np.ndarray
    timings: dict[str, float]


def correspondences(model: MatrModel, sample_id: str, image: np.ndarray, points: np.ndarray, colors: np.ndarray, device: torch.device, prior: np.ndarray | None) -> Correspondences:
    """The model's correspondences for one image-cloud pair, the cloud seen from the pose `prior` (see
    `MatrConfig.cloud_frame`; the point subsample is seeded by the sample id and the config seed, so a
    rerun gives the same answer)."""
    cfg = model.config
    start = time.perf_counter()
    pair = prepare_pair(image, points, colors, cfg, np.random.default_rng(seed_for(sample_id, cfg.seed)), prior)
    if pair is None:
        return Correspondences(np.zeros((0, 2), np.float32), np.zeros((0, 3), np.float32), np.zeros(0, np.float32), {"preprocess": time.perf_counter() - start})
    batch = collate([pair]).to(device)
    preprocess = time.perf_counter() - start
    found, _ = run_matching(model, batch, pair, points)
    found.timings = {"preprocess": preprocess, **found.timings}
    return found


def run_matching(model: MatrModel, batch: MatrBatch, pair: PreparedPair, points: np.ndarray) -> tuple[Correspondences, Matches]:
    """`model.match` on a collated pair (in eval mode), its answer in stored-image pixels and rows of the
    input cloud `points`, with the stage timings of `match`; also the raw `Matches`."""
    was_training = model.training
    model.eval()
    try:
        matches, timings = model.match(batch)
    finally:
        model.train(was_training)
    pixels = pixel_coordinates(matches.pixels.cpu().numpy(), model.config, pair.stored_size)
    rows = pair.point_ids[matches.points.cpu().numpy()]
    cloud = np.asarray(points, np.float32)[rows]
    return Correspondences(pixels, cloud, matches.scores.float().cpu().numpy(), dict(timings)), matches
