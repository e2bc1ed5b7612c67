"""The training loop: fragment-wise hold-out, Adam with a per-epoch decay, a checkpoint and a log line
per epoch, resume from the newest checkpoint, and the final model. What it trains (model class, pair
Dataset, collate, validation prediction) is a `Recipe`: MATR's by default, a derived method's otherwise.

Determinism: the model is initialised from the seed; each epoch's order is a permutation drawn from
(seed, epoch) and each item's randomness from (seed, epoch, index) (see data.py); nothing else draws
random numbers. Two runs with one seed on one device (and thread count) give identical weights, and a
resumed training continues exactly as an uninterrupted one would have.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from i2pbench.convert.overlap import sample_overlap
from i2pbench.geometry import perturb_pose, seed_for
from i2pbench.metrics import inlier_ratio_3d, metric_scale
from i2pbench.sample import Sample

from . import checkpoint
from .config import MatrConfig, is_checkpoint_file, training_key
from .data import TrainingPairs, collate, subsample_ids
from .inference import Correspondences, correspondences
from .model import MatrModel
from .official import project_state, read_official_checkpoint
from .pointcloud import calibrate_neighbor_limits

VALIDATION_RADIUS_M = 0.05  # the IR radius of MATR's evaluation
CALIBRATION_STREAM = 7351  # random stream of the calibration subsample (seeded with the training seed)


def training_seed(config: MatrConfig, fit_seed: int) -> int:
    """One 32-bit seed from the config's seed and the run's seed."""
    return int(np.random.SeedSequence([config.seed, fit_seed]).generate_state(1)[0])


def fragment_of(sample: Sample) -> tuple[str, ...]:
    """The fragment a sample's cloud comes from: (dataset, scene, sequence, anchor frame); samples of
    one fragment share their cloud, so they are held out together."""
    return (sample.dataset, sample.scene, sample.sequence, str(sample.source.get("anchor_frame", "")))


def split_by_fragment(fragments: Sequence[tuple[str, ...]], fraction: float) -> tuple[list[int], list[int]]:
    """(training indices, held-out indices): round(fraction * F) of the F distinct fragments, evenly
    spaced over their sorted order, at least one when fraction > 0 and F >= 2, never all."""
    distinct = sorted(set(fragments))
    count = min(max(round(fraction * len(distinct)), 1 if fraction > 0 else 0), len(distinct) - 1)
    held = set()
    if count > 0:
        held = {distinct[k] for k in np.unique(np.round(np.linspace(0, len(distinct) - 1, count + 2)[1:-1]).astype(int))}
    train = [k for k, f in enumerate(fragments) if f not in held]
    val = [k for k, f in enumerate(fragments) if f in held]
    return train, val


def with_calibrated_limits(config: MatrConfig, samples: Sequence[Sample], indices: Sequence[int], seed: int) -> MatrConfig:
    """Official fidelity without `neighbor_limits`: the config with limits calibrated on the training
    clouds (each subsampled to max_points, in order, until the calibration has seen enough points);
    otherwise the config as it is."""
    if config.fidelity != "official" or config.neighbor_limits:
        return config
    rng = np.random.default_rng([seed, CALIBRATION_STREAM])
    clouds = (samples[k].points[subsample_ids(len(samples[k].points), config.max_points, rng)] for k in indices)
    return dataclasses.replace(config, neighbor_limits=calibrate_neighbor_limits(clouds, config.num_stages, config.base_voxel, config.kpconv_radius))


def import_official(config: MatrConfig, workdir: Path, device: torch.device, recipe: Recipe) -> MatrModel:
    """The model of the official checkpoint `config.weights` (with the config's calibrated neighbour
    limits), saved as this workdir's final model."""
    model = recipe.model(config)
    state = project_state(read_official_checkpoint(config.weights))
    model.load_state_dict({**state, "neighbor_limits": model.neighbor_limits})
    checkpoint.save_model(workdir, model, training_key(config), 0)
    return model.to(device)


def overlapping_pairs(samples: Sequence[Sample], indices: Sequence[int], min_overlap: float) -> list[int]:
    """The indices whose sample's image-cloud overlap (stored, else recomputed) is at least `min_overlap`."""
    if min_overlap <= 0:
        return list(indices)
    kept = []
    for k in indices:
        value = samples[k].overlap
        if not np.isfinite(value):
            value = sample_overlap(samples[k])
        if value >= min_overlap:
            kept.append(k)
    return kept


def run_epoch(model: MatrModel, loader: DataLoader, optimizer: torch.optim.Optimizer, device: torch.device, epoch: int) -> dict[str, float]:
    """One pass over the loader; the mean of each loss over its pairs."""
    model.train()
    totals: dict[str, float] = {}
    count = 0
    bar = tqdm(loader, desc=f"matr epoch {epoch + 1}", unit="pair", leave=False, disable=None)
    for batch in bar:
        if batch is None:
            continue
        losses = model.losses(batch.to(device))
        if not torch.isfinite(losses["loss"]):
            raise FloatingPointError(f"matr: non-finite loss {float(losses['loss'])} at epoch {epoch + 1}")
        optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        optimizer.step()
        count += 1
        for name, value in losses.items():
            totals[name] = totals.get(name, 0.0) + float(value.detach())
        bar.set_postfix({name: f"{total / count:.3f}" for name, total in totals.items()})
    return {name: total / max(count, 1) for name, total in totals.items()}


def validation_prior(sample: Sample, config: MatrConfig) -> np.ndarray:
    """A pose prior for a held-out training sample: its GT moved by the augmentation's magnitudes (a
    rotation of aug_rotation_deg, a translation of sqrt(3) aug_translation_m), seeded by the sample id."""
    rng = np.random.default_rng(seed_for(sample.sample_id, config.seed))
    return perturb_pose(sample.T_cam_from_cloud, config.aug_rotation_deg, np.sqrt(3) * config.aug_translation_m, rng)


def predict_sample(model: MatrModel, sample: Sample, device: torch.device) -> Correspondences:
    """MATR's prediction on a held-out sample (what validation scores)."""
    return correspondences(model, sample.sample_id, sample.image, sample.points, sample.colors, device, validation_prior(sample, model.config))


@dataclass(frozen=True)
class Recipe:
    """What the loop trains: the model class (built from the config), the Dataset of training pairs
    (`TrainingPairs`' signature), the DataLoader's collate function and the validation prediction.
    MATR's is `MATR_RECIPE`; a method built on MATR hands in its own."""

    model: Callable[[MatrConfig], MatrModel]
    dataset: Callable[[Sequence[Sample], Sequence[int], MatrConfig, int], TrainingPairs]
    collate: Callable
    predict: Callable[[MatrModel, Sample, torch.device], Correspondences]


MATR_RECIPE = Recipe(MatrModel, TrainingPairs, collate, predict_sample)


def validate(model: MatrModel, samples: Sequence[Sample], device: torch.device, predict: Callable = predict_sample) -> dict[str, float]:
    """Mean IR (3D, 5 cm, from the sample's depth and GT pose) and mean number of correspondences of
    the model's predictions (`predict`) on held-out samples (NaN IR without any)."""
    irs, counts = [], []
    for sample in samples:
        found = predict(model, sample, device)
        counts.append(len(found.pixels))
        if sample.depth is not None and len(found.pixels):
            ir = inlier_ratio_3d(found.pixels, found.points, sample.depth_m, sample.intrinsics, sample.T_cam_from_cloud, VALIDATION_RADIUS_M, metric_scale(sample))
            if math.isfinite(ir):
                irs.append(ir)
    return {"val_ir": float(np.mean(irs)) if irs else float("nan"), "val_correspondences": float(np.mean(counts)) if counts else 0.0, "val_samples": len(samples)}


def build_training(
    config: MatrConfig, seed: int, device: torch.device, model_cls: Callable[[MatrConfig], MatrModel] = MatrModel
) -> tuple[MatrModel, torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    """A freshly initialised model (from `seed`) on `device`, its Adam optimizer and decay schedule."""
    torch.manual_seed(seed)
    model = model_cls(config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=config.lr_decay)
    return model, optimizer, scheduler


def load_start_state(model: MatrModel, state: dict[str, torch.Tensor]) -> None:
    """Load the weights a training starts from: all of the model's, or (a method built on MATR starting
    from MATR's weights) all of MATR's part, its own modules keeping their initialisation."""
    missing, unexpected = model.load_state_dict(state, strict=False)
    own = set(model.state_dict()) - set(MatrModel(model.config).state_dict()) if type(model) is not MatrModel else set()
    if unexpected or set(missing) - own:
        raise checkpoint.WorkdirMismatch(f"start weights do not fit the {type(model).__name__}: missing {sorted(set(missing) - own)[:5]}, unexpected {sorted(unexpected)[:5]}")


def train(
    config: MatrConfig,
    samples: Sequence[Sample],
    workdir: Path,
    fit_seed: int = 0,
    device: str | torch.device = "cpu",
    recipe: Recipe = MATR_RECIPE,
    init_state: dict[str, torch.Tensor] | None = None,
) -> MatrModel:
    """Train (or resume training) into `workdir` what `recipe` names; returns the trained model (module
    docstring). `init_state` (a fine-tuning start) replaces the fresh initialisation unless a
    checkpoint is resumed."""
    device = torch.device(device)
    workdir = Path(workdir)
    checkpoint.check_or_write_config(workdir, config)
    key = training_key(config)
    seed = training_seed(config, fit_seed)
    fragments = [fragment_of(samples[k]) for k in range(len(samples))]
    train_idx, val_idx = split_by_fragment(fragments, config.val_fraction)
    train_idx = overlapping_pairs(samples, train_idx, config.min_pair_overlap)
    if not train_idx:
        raise ValueError(f"matr: no training samples (min_pair_overlap {config.min_pair_overlap})")
    config = with_calibrated_limits(config, samples, train_idx, seed)
    if is_checkpoint_file(config.weights):
        return import_official(config, workdir, device, recipe)
    val_samples = [samples[k] for k in val_idx[:: max(1, math.ceil(len(val_idx) / config.val_max_samples))]][: config.val_max_samples]

    model, optimizer, scheduler = build_training(config, seed, device, recipe.model)
    start = 0
    state = checkpoint.latest_checkpoint(workdir, key)
    if state is None and init_state is not None:
        load_start_state(model, init_state)
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        start = int(state["epoch"])
    checkpoint.truncate_log(workdir, start)
    dataset = recipe.dataset(samples, train_idx, config, seed)
    for epoch in range(start, config.epochs):
        began = time.perf_counter()
        dataset.set_epoch(epoch)
        order = np.random.default_rng([seed, epoch]).permutation(len(dataset)).tolist()
        loader = DataLoader(dataset, batch_size=1, sampler=order, collate_fn=recipe.collate, num_workers=config.num_workers)
        lr = optimizer.param_groups[0]["lr"]
        losses = run_epoch(model, loader, optimizer, device, epoch)
        scheduler.step()
        record = {"epoch": epoch + 1, "lr": lr, **losses, **validate(model, val_samples, device, recipe.predict), "train_samples": len(train_idx)}
        record["seconds"] = time.perf_counter() - began
        checkpoint.append_log(workdir, record)
        checkpoint.save_checkpoint(workdir, epoch + 1, key, {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict()})
    checkpoint.save_model(workdir, model, key, config.epochs)
    return model
