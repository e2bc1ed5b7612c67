"""The data pipeline: one image-cloud pair made ready for the model (resized image, subsampled and, in
training, augmented cloud, the KPConv pyramid, the node partition and the ground truth), the torch
`Dataset` over training samples and the collate function that turns one prepared pair into tensors.

Everything random here draws from a numpy Generator handed in by the caller: training items use
(seed, epoch, index), inference subsamples use (sample id, seed), so results never depend on the
number of DataLoader workers or on the order items are loaded in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import lru_cache

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import Tensor
from torch.utils.data import Dataset

from i2pbench.geometry import invert, make_pose, resize_image, transform
from i2pbench.sample import Sample

from .backbone3d import PyramidTensors
from .config import MatrConfig, inference_max_points, stage_limits
from .gt_matches import CoarseTruth, MatchGeometry, coarse_overlaps, fine_matches
from .patches import patch_pyramid
from .pointcloud import NodePartition, PointPyramid, build_pyramid, partition_to_nodes


@dataclass
class Truth:
    """Training targets of one pair: the coarse overlaps and the sampled fine GT matches (pixel flat
    indices, point indices) with the (M, M) 3D and 2D distances among them, and the GT pose of the
    pair's (augmented) points."""

    coarse: CoarseTruth
    pixels: np.ndarray
    points: np.ndarray
    dist_3d: np.ndarray
    dist_2d: np.ndarray
    T_cam_from_points: np.ndarray | None = None


@dataclass
class PreparedPair:
    """One pair ready for collation. `point_ids` maps the model's points to rows of the input cloud;
    `points` are those rows (augmented in training); `stored_size` is the input image's (width, height)."""

    image: np.ndarray  # (C, H, W) float32
    stored_size: tuple[int, int]
    point_ids: np.ndarray
    points: np.ndarray
    feats: np.ndarray  # (N, C_in) float32
    pyramid: PointPyramid
    nodes: NodePartition
    truth: Truth | None = None


@dataclass
class MatrBatch:
    """A collated pair as tensors (the model takes one pair at a time, as MATR)."""

    image: Tensor  # (1, C, H, W)
    feats: Tensor  # (N, C_in)
    pyramid: PyramidTensors
    node_patches: Tensor  # (N_nodes, K), N = padding
    node_valid: Tensor  # (N_nodes,)
    # (P,) patches (all levels) with depth: official coarse matching skips the others; None = all. The
    # benchmark's predict has no depth (a method never sees it), so only a caller with depth sets it.
    patch_valid: Tensor | None = None
    coarse_patches: Tensor | None = None
    coarse_nodes: Tensor | None = None
    coarse_min_overlap: Tensor | None = None
    coarse_max_overlap: Tensor | None = None
    fine_pixels: Tensor | None = None
    fine_points: Tensor | None = None
    fine_dist_3d: Tensor | None = None
    fine_dist_2d: Tensor | None = None

    def to(self, device: torch.device | str) -> "MatrBatch":
        """The batch with every tensor on `device`."""

        def move(value):
            if isinstance(value, Tensor):
                return value.to(device)
            if isinstance(value, PyramidTensors):
                return PyramidTensors(*[[t.to(device) for t in getattr(value, f.name)] for f in fields(value)])
            return value

        return type(self)(**{f.name: move(getattr(self, f.name)) for f in fields(self)})


BT709_LUMA = np.array([0.2125, 0.7154, 0.0721])  # skimage.color.rgb2gray


@lru_cache(maxsize=8)
def cached_patch_pyramid(height: int, width: int, coarse_grid: tuple[int, int], levels: int, stride: int) -> tuple[np.ndarray, ...]:
    """`patch_pyramid`, computed once per image layout."""
    return tuple(patch_pyramid(height, width, coarse_grid, levels, stride))


def image_array(image: np.ndarray, config: MatrConfig) -> np.ndarray:
    """(C, H, W) float32 model input: RGB in [-1, 1], or (input_color off) the grey image in [0, 1]
    minus its mean (as MATR; official fidelity: BT.709 grey as skimage, project: OpenCV's BT.601),
    resized to the model size."""
    resized = cv2.resize(np.ascontiguousarray(image), (config.image_width, config.image_height), interpolation=cv2.INTER_AREA)
    if config.input_color:
        return (resized.astype(np.float32) / 127.5 - 1.0).transpose(2, 0, 1).copy()
    if config.fidelity == "official":  # skimage's rgb2gray (BT.709 luma), as vision3d reads 7-Scenes
        gray = (resized.astype(np.float64) / 255.0 @ BT709_LUMA).astype(np.float32)
    else:
        gray = cv2.cvtColor(resized, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    return (gray - gray.mean())[None]


def patch_validity(depth_m: np.ndarray, config: MatrConfig) -> np.ndarray:
    """(P,) bool over the patches of every level (model-input size `depth_m`): some pixel of the patch's
    fine-matching table has a depth in (0, depth_limit] (MATR's `img_node_masks`)."""
    valid = ((depth_m > 0) & (depth_m <= config.depth_limit)).reshape(-1)
    tables = cached_patch_pyramid(config.image_height, config.image_width, config.coarse_grid, config.patch_levels, config.patch_stride)
    return np.concatenate([valid[table].any(1) for table in tables])


def point_features(colors: np.ndarray, config: MatrConfig) -> np.ndarray:
    """(N, 4) [1, r, g, b] with colours in [0, 1], or (N, 1) ones without input_color."""
    ones = np.ones((len(colors), 1), np.float32)
    return np.concatenate([ones, colors.astype(np.float32) / 255.0], 1) if config.input_color else ones


def subsample_ids(n: int, max_points: int | None, rng: np.random.Generator) -> np.ndarray:
    """Sorted ids of a random subset of at most max_points of n points (None: all)."""
    if max_points is None or n <= max_points:
        return np.arange(n)
    return np.sort(rng.choice(n, max_points, replace=False))


def random_motion(rng: np.random.Generator, config: MatrConfig, center: np.ndarray) -> np.ndarray:
    """MATR's augmentation: a rotation of up to aug_rotation_deg about a random axis and a
    N(0, aug_translation_m) translation per axis, both about `center` (4x4, moves cloud points)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(config.aug_rotation_deg) * rng.random()
    R = Rotation.from_rotvec(angle * axis).as_matrix()
    t = rng.normal(size=3) * config.aug_translation_m
    return make_pose(np.eye(3), center) @ make_pose(R, t) @ make_pose(np.eye(3), -center)


def prepare_pair(image: np.ndarray, points: np.ndarray, colors: np.ndarray, config: MatrConfig, rng: np.random.Generator, prior: np.ndarray | None = None) -> PreparedPair | None:
    """The model input of an image and a cloud (no ground truth; `test_max_points` of its points); None
    for an empty cloud. With `cloud_frame = "prior"` the points are moved into the camera of `prior`
    (T_cam_from_cloud)."""
    ids = subsample_ids(len(points), inference_max_points(config), rng)
    if len(ids) == 0:
        return None
    pts = np.asarray(points, np.float64)[ids]
    if config.cloud_frame == "prior":
        if prior is None:
            raise ValueError("matr with cloud_frame = 'prior' needs the pose prior")
        pts = transform(np.asarray(prior, np.float64), pts)
    return _assemble(image, ids, pts.astype(np.float32), point_features(np.asarray(colors)[ids], config), config)


def _assemble(image: np.ndarray, ids: np.ndarray, pts: np.ndarray, feats: np.ndarray, config: MatrConfig) -> PreparedPair:
    pyramid = build_pyramid(pts, config.num_stages, config.base_voxel, config.kpconv_radius, stage_limits(config), config.fidelity == "official")
    nodes = partition_to_nodes(pts, pyramid.points[-1], config.points_per_node, config.min_node_size)
    h, w = image.shape[:2]
    return PreparedPair(image_array(image, config), (w, h), ids, pts, feats, pyramid, nodes)


def prepare_training_pair(sample: Sample, config: MatrConfig, rng: np.random.Generator, augment: bool) -> PreparedPair | None:
    """The model input of a training sample with its ground truth from depth and the GT pose; with
    `augment`, the cloud is moved by `random_motion` (the GT pose compensates) and jittered."""
    if sample.depth is None:
        raise ValueError(f"{sample.sample_id}: matr trains on depth-derived GT matches; this sample has no depth")
    ids = subsample_ids(len(sample.points), config.max_points, rng)
    if len(ids) == 0:
        return None
    pts = sample.points[ids].astype(np.float64)
    T = np.asarray(sample.T_cam_from_cloud, np.float64)
    if config.cloud_frame == "prior":  # into the GT camera; the augmentation then plays the prior's error
        pts, T = transform(T, pts), np.eye(4)
    if augment:
        motion = random_motion(rng, config, pts.mean(0))
        pts = pts @ motion[:3, :3].T + motion[:3, 3]
        T = T @ invert(motion)
        pts = pts + (rng.random(pts.shape) - 0.5) * config.aug_noise_m
    pair = _assemble(sample.image, ids, pts.astype(np.float32), point_features(sample.colors[ids], config), config)
    depth, K = resize_image(sample.depth_m, sample.intrinsics, config.image_width, config.image_height, nearest=True)
    geo = MatchGeometry.from_depth(depth, K, pair.points, T, config.depth_limit)
    tables = list(cached_patch_pyramid(config.image_height, config.image_width, config.coarse_grid, config.patch_levels, config.patch_stride))
    coarse = coarse_overlaps(geo, tables, pair.nodes, config.gt_radius_3d, config.gt_radius_2d)
    pixels, matched = fine_matches(geo, config.gt_radius_3d, config.gt_radius_2d)
    if len(pixels) > config.fine_loss_samples:
        pick = np.sort(rng.choice(len(pixels), config.fine_loss_samples, replace=False))
        pixels, matched = pixels[pick], matched[pick]
    dist_3d = np.linalg.norm(geo.pixel_xyz[pixels][:, None] - geo.point_xyz[matched][None], axis=-1)
    with np.errstate(invalid="ignore"):
        dist_2d = np.linalg.norm(geo.pixel_uv[pixels][:, None] - geo.point_uv[matched][None], axis=-1)
    dist_2d = np.nan_to_num(dist_2d, nan=np.inf)
    pair.truth = Truth(coarse, pixels, matched, dist_3d.astype(np.float32), dist_2d.astype(np.float32), T)
    return pair


def collate(pairs: Sequence[PreparedPair | None]) -> MatrBatch | None:
    """One prepared pair as a `MatrBatch`, None for an empty one (the DataLoader's collate_fn: `Sample`
    and these pairs are no tensors, which torch's default collate needs; batch size must be 1)."""
    if len(pairs) != 1:
        raise ValueError(f"matr trains on one pair at a time (batch size 1, as MATR), got {len(pairs)}")
    pair = pairs[0]
    if pair is None:
        return None
    p = pair.pyramid
    as_t = torch.from_numpy
    pyramid = PyramidTensors(
        [as_t(np.ascontiguousarray(x)) for x in p.points], [as_t(x) for x in p.neighbors], [as_t(x) for x in p.pooling],
        [as_t(x) for x in p.upsampling], [as_t(x) for x in p.upsampling_weights],
    )  # fmt: skip
    batch = MatrBatch(as_t(pair.image)[None], as_t(pair.feats), pyramid, as_t(pair.nodes.patches), as_t(pair.nodes.valid))
    truth = pair.truth
    if truth is not None:
        c = truth.coarse
        batch.coarse_patches, batch.coarse_nodes = as_t(c.patches), as_t(c.nodes)
        batch.coarse_min_overlap = as_t(np.minimum(c.image_overlap, c.point_overlap))
        batch.coarse_max_overlap = as_t(np.maximum(c.image_overlap, c.point_overlap))
        batch.fine_pixels, batch.fine_points = as_t(truth.pixels), as_t(truth.points)
        batch.fine_dist_3d, batch.fine_dist_2d = as_t(truth.dist_3d), as_t(truth.dist_2d)
    return batch


class TrainingPairs(Dataset):
    """Map-style Dataset of prepared training pairs over chosen indices of an indexable sample source
    (such as the runner's `TrainSamples`); call `set_epoch` before each epoch's DataLoader. `prepare`
    makes one pair (a derived method's Dataset sets its own)."""

    prepare = staticmethod(prepare_training_pair)

    def __init__(self, samples: Sequence[Sample], indices: Sequence[int], config: MatrConfig, seed: int, augment: bool = True):
        self.samples, self.indices, self.config, self.seed, self.augment = samples, list(indices), config, seed, augment
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int) -> PreparedPair | None:
        index = self.indices[k]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        return self.prepare(self.samples[index], self.config, rng, self.augment)
