"""Hg-I2P's data pipeline: MATR's prepared pair (`i2pbench.methods.matr.data`) plus the pair's regions
(`regions.py`), collated into an `HgBatch`, a `MatrBatch` with the region tensors.

The regions are built in the pair's frame (the frame of `PreparedPair.points`), so the pose prior
they see is the prior in that frame (`pair_prior`). With MATR's default `cloud_frame = "prior"` the
points were moved into the prior's camera, so that prior is the identity at predict time and in
training, where MATR's augmentation plays the prior's error. With `cloud_frame = "stored"` it is the
runner's prior at predict time, and in training the GT pose of the (augmented) pair perturbed by
exactly the configured prior noise (`prior_noise_deg`, `prior_noise_m`), drawn from the item's
generator after MATR's, so training pairs stay a function of (seed, epoch, index).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor

from i2pbench.geometry import perturb_pose
from i2pbench.methods.matr.data import MatrBatch, PreparedPair, TrainingPairs, collate as matr_collate, prepare_pair, prepare_training_pair
from i2pbench.sample import Sample

from .config import HgI2PConfig
from .regions import Regions, make_regions


@dataclass
class HgPair(PreparedPair):
    """A MATR pair with its regions, the stored image's K and the pose prior it was made with."""

    regions: Regions | None = None
    K: np.ndarray | None = None
    prior: np.ndarray | None = None


@dataclass
class HgBatch(MatrBatch):
    """A `MatrBatch` with the region tensors (see `regions.Regions`) and, in training, the GT edges."""

    pixel_region: Tensor | None = None  # (H*W,)
    point_region: Tensor | None = None  # (A,)
    centres_2d: Tensor | None = None  # (M, 2)
    projected_3d: Tensor | None = None  # (N, 2)
    prior_mask: Tensor | None = None  # (M, N) float 0 / 1
    centre_pixels: Tensor | None = None  # (M,)
    centre_points: Tensor | None = None  # (N,)
    edge_target: Tensor | None = None  # (M, N)


def with_regions(pair: PreparedPair, seg2d: np.ndarray, seg3d: np.ndarray, K: np.ndarray, prior: np.ndarray, config: HgI2PConfig, edges: np.ndarray | None = None) -> HgPair:
    """`pair` with the regions of `seg2d` (stored image) and `seg3d` (input cloud; the pair's rows are
    taken) under `prior`."""
    regions = make_regions(np.asarray(seg2d), np.asarray(seg3d)[pair.point_ids], pair.points, np.asarray(K, np.float64), prior, config, edges)
    return HgPair(**{f.name: getattr(pair, f.name) for f in fields(PreparedPair)}, regions=regions, K=np.asarray(K, np.float64), prior=np.asarray(prior, np.float64))


def prepare_hg_pair(
    image: np.ndarray, points: np.ndarray, colors: np.ndarray, seg2d: np.ndarray, seg3d: np.ndarray, K: np.ndarray, prior: np.ndarray, config: HgI2PConfig, rng: np.random.Generator
) -> HgPair | None:
    """The model input of a test pair under the runner's `prior` (no ground truth); None for an empty cloud."""
    pair = prepare_pair(image, points, colors, config, rng, prior)
    return None if pair is None else with_regions(pair, seg2d, seg3d, K, pair_prior(prior, config), config)


def pair_prior(prior: np.ndarray, config: HgI2PConfig) -> np.ndarray:
    """The pose prior in the pair's frame: the identity when MATR moved the points into the prior's
    camera (`cloud_frame = "prior"`), else `prior` itself."""
    return np.eye(4) if config.cloud_frame == "prior" else np.asarray(prior, np.float64)


def training_prior(T: np.ndarray, config: HgI2PConfig, rng: np.random.Generator) -> np.ndarray:
    """A training pair's prior in its frame (module docstring): the identity for `cloud_frame =
    "prior"`, else its GT pose `T` perturbed by exactly the configured prior noise (the GT itself for no
    noise)."""
    if config.cloud_frame == "prior":
        return np.eye(4)
    return perturb_pose(T, config.prior_noise_deg, config.prior_noise_m, rng)


def prepare_hg_training_pair(sample: Sample, config: HgI2PConfig, rng: np.random.Generator, augment: bool) -> HgPair | None:
    """MATR's training pair of a sample with its regions and GT edges, under a training prior."""
    if sample.seg2d is None or sample.seg3d is None or sample.edges is None:
        raise ValueError(f"{sample.sample_id}: hgi2p trains on segments and GT edges; run `i2pbench segment` on the data first")
    pair = prepare_training_pair(sample, config, rng, augment)
    if pair is None:
        return None
    prior = training_prior(pair.truth.T_cam_from_points, config, rng)
    return with_regions(pair, sample.seg2d, sample.seg3d, sample.intrinsics, prior, config, sample.edges)


def collate(pairs: Sequence[HgPair | None]) -> HgBatch | None:
    """One prepared pair as an `HgBatch` (MATR's collate plus the regions), None for an empty one."""
    batch = matr_collate(pairs)
    if batch is None:
        return None
    r = pairs[0].regions
    as_t = torch.from_numpy
    target = None if r.edge_target is None else as_t(r.edge_target)
    return HgBatch(
        **{f.name: getattr(batch, f.name) for f in fields(MatrBatch)},
        pixel_region=as_t(r.pixel_region), point_region=as_t(r.point_region), centres_2d=as_t(r.centres_2d),
        projected_3d=as_t(r.projected_3d), prior_mask=as_t(r.mask.astype(np.float32)), centre_pixels=as_t(r.centre_pixels),
        centre_points=as_t(r.centre_points), edge_target=target,
    )  # fmt: skip


class HgTrainingPairs(TrainingPairs):
    """MATR's training Dataset over `prepare_hg_training_pair`."""

    prepare = staticmethod(prepare_hg_training_pair)
