"""The graph's vertices on the data side (numpy): which 2D and 3D segments of a pair take part, where
their pixels and points are, their centres, the prior mask and (in training) the GT edge matrix.

- 2D regions: the labels of the stored seg2d (0 = none) that still cover a pixel of the model-input
  map (nearest-neighbour resize); at most `max_regions`, the largest by stored area. Centre: the mean
  (u, v) of its stored pixels. Centre pixel (the demo's sample): its model-input pixel nearest to the
  mean of its model-input pixels.
- 3D regions: the seg3d ids (-1 = none) of the model's points; at most `max_regions`, the largest.
  Centre: the mean of its model points. Centre point: its model point nearest to that mean.
- Prior mask (Appendix B, with the prior instead of the identity): 3D centres projected with the pose
  prior; (i, j) is kept when the projection is in front of the camera and within tau_j of the 2D
  centre i, tau_j = tau_2d + f * (theta + t / z_j) for an expected prior noise of theta rad and t m
  (0 by default: tau_2d alone) at the centre's depth z_j under the prior, f the mean focal length.
- GT edges: the sample's `edges` (IoU of 2D segment i and the projected 3D segment j under the GT
  pose) as a dense (M, N) matrix over the kept regions.
Region indices are compact (0..M-1, 0..N-1); `ids_2d` / `ids_3d` give the segment ids back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from i2pbench.geometry import project, transform
from i2pbench.segment.base import resize_labels

from .config import HgI2PConfig


@dataclass
class Regions:
    """A pair's regions (module docstring): per model-input pixel (H*W,) and model point (A,) the compact
    region index or -1; per region its segment id, centre, centre pixel or point; the projected 3D
    centres (stored pixels, `in_front`), the (M, N) prior mask and, in training, the GT edge matrix."""

    ids_2d: np.ndarray  # (M,) int64 seg2d labels
    ids_3d: np.ndarray  # (N,) int64 seg3d ids
    pixel_region: np.ndarray  # (H*W,) int64
    point_region: np.ndarray  # (A,) int64
    centres_2d: np.ndarray  # (M, 2) float32 stored-image (u, v)
    centres_3d: np.ndarray  # (N, 3) float64, frame of the model points
    projected_3d: np.ndarray  # (N, 2) float32 stored-image (u, v) under the prior (0 where behind)
    in_front: np.ndarray  # (N,) bool
    mask: np.ndarray  # (M, N) bool
    centre_pixels: np.ndarray  # (M,) int64 model-input flat pixel
    centre_points: np.ndarray  # (N,) int64 model point
    edge_target: np.ndarray | None = None  # (M, N) float32 GT IoU

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.ids_2d), len(self.ids_3d)


def _largest(labels: np.ndarray, counts: np.ndarray, limit: int) -> np.ndarray:
    """The `limit` labels with the largest counts (ties: smaller label first), in label order."""
    order = np.lexsort((labels, -counts))[:limit]
    return np.sort(labels[order])


def _compact(values: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """Each value's index in the sorted `kept`, -1 for values not kept."""
    if len(kept) == 0:
        return np.full(len(values), -1, np.int64)
    pos = np.minimum(np.searchsorted(kept, values), len(kept) - 1)
    return np.where(kept[pos] == values, pos, -1).astype(np.int64)


def _region_means(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n, D) mean of `values` (K, D) over the rows of each index 0..n-1 (index -1 rows ignored)."""
    keep = index >= 0
    counts = np.bincount(index[keep], minlength=n)
    sums = np.stack([np.bincount(index[keep], weights=values[keep, d], minlength=n) for d in range(values.shape[1])], 1)
    return sums.reshape(n, values.shape[1]) / np.maximum(counts, 1)[:, None]


def _nearest_member(index: np.ndarray, coords: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Per region r, the row of `coords` with index r nearest to centres[r] (first on ties)."""
    rows = np.flatnonzero(index >= 0)
    d = np.linalg.norm(coords[rows] - centres[index[rows]], axis=1)
    order = np.lexsort((rows, d, index[rows]))  # by region, then distance, then row
    first = np.ones(len(order), bool)
    first[1:] = index[rows][order][1:] != index[rows][order][:-1]
    out = np.zeros(len(centres), np.int64)
    out[index[rows][order][first]] = rows[order][first]
    return out


def image_regions(seg2d: np.ndarray, model_size: tuple[int, int], limit: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ids, per model pixel compact index, stored centres (u, v), centre model pixels) of the 2D regions."""
    width, height = model_size
    small = resize_labels(seg2d, (height, width)).reshape(-1).astype(np.int64)
    present = np.unique(small[small > 0])
    labels = seg2d.reshape(-1).astype(np.int64)
    h, w = seg2d.shape
    flat = np.arange(h * w)
    area = np.bincount(labels)
    ids = _largest(present, area[present], limit)
    pixel_region = _compact(small, ids)
    centres = np.stack([np.bincount(labels, weights=flat % w)[ids], np.bincount(labels, weights=flat // w)[ids]], 1) / area[ids][:, None]
    grid = np.stack(np.meshgrid(np.arange(width), np.arange(height)), -1).reshape(-1, 2).astype(np.float64)
    model_means = _region_means(pixel_region, grid, len(ids))
    return ids, pixel_region, centres.astype(np.float32), _nearest_member(pixel_region, grid, model_means)


def cloud_regions(seg3d: np.ndarray, points: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ids, per point compact index, centres, centre points) of the 3D regions of the model's points."""
    labelled = seg3d[seg3d >= 0].astype(np.int64)
    present, counts = np.unique(labelled, return_counts=True)
    ids = _largest(present, counts, limit)
    point_region = _compact(seg3d.astype(np.int64), ids)
    centres = _region_means(point_region, points.astype(np.float64), len(ids))
    return ids, point_region, centres, _nearest_member(point_region, points.astype(np.float64), centres)


def prior_mask(centres_2d: np.ndarray, centres_3d: np.ndarray, prior: np.ndarray, K: np.ndarray, config: HgI2PConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask (M, N), projected 3D centres (N, 2), in front (N,)) under the pose prior (module docstring)."""
    uv, z = project(transform(prior, centres_3d), K)
    in_front = z > 1e-6
    uv = np.where(in_front[:, None], uv, 0.0)
    focal = 0.5 * (K[0, 0] + K[1, 1])
    tau = config.tau_2d + focal * (np.radians(config.prior_noise_deg) + config.prior_noise_m / np.where(in_front, z, 1.0))
    dist = np.linalg.norm(centres_2d[:, None, :].astype(np.float64) - uv[None], axis=-1)
    return (dist <= tau[None]) & in_front[None], uv.astype(np.float32), in_front


def edge_matrix(edges: np.ndarray, ids_2d: np.ndarray, ids_3d: np.ndarray) -> np.ndarray:
    """The (M, N) GT IoU of the kept regions from a structured edge array (i, j, iou)."""
    out = np.zeros((len(ids_2d), len(ids_3d)), np.float32)
    rows = _compact(np.asarray(edges["i"], np.int64), ids_2d)
    cols = _compact(np.asarray(edges["j"], np.int64), ids_3d)
    keep = (rows >= 0) & (cols >= 0)
    out[rows[keep], cols[keep]] = edges["iou"][keep]
    return out


def make_regions(
    seg2d: np.ndarray, seg3d: np.ndarray, points: np.ndarray, K: np.ndarray, prior: np.ndarray, config: HgI2PConfig, edges: np.ndarray | None = None
) -> Regions:
    """The regions of a pair: `seg2d` of the stored image, `seg3d` and `points` of the model's points (in
    the frame `prior` maps to the camera), `K` of the stored image; `edges` in training."""
    ids_2d, pixel_region, centres_2d, centre_pixels = image_regions(seg2d, (config.image_width, config.image_height), config.max_regions)
    ids_3d, point_region, centres_3d, centre_points = cloud_regions(seg3d, points, config.max_regions)
    mask, projected, in_front = prior_mask(centres_2d, centres_3d, prior, K, config)
    target = None if edges is None else edge_matrix(edges, ids_2d, ids_3d)
    return Regions(ids_2d, ids_3d, pixel_region, point_region, centres_2d, centres_3d, projected, in_front, mask, centre_pixels, centre_points, target)
