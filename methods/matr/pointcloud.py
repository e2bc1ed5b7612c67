"""The point side of the data pipeline (numpy + scipy cKDTree): the voxel-grid pyramid of KPConv
stages with their radius neighbours, pooling and upsampling indices, and the point-to-node partition.

Index conventions: neighbour tables are (M, H) int64 indices into the support points, padded with the
support size N (a "shadow" index the model maps to a zero feature). Every table is sorted by distance.

Upsampling (decoder) weights: project = the 3 nearest coarser points, 1/d; official (vision3d's
`knn_interpolate_pack_mode`) = every coarser point within the coarser stage's radius (at most its
neighbour limit), 1/d^2. Neighbour limits: one fixed limit (project) or per stage, calibrated on
training clouds as vision3d's `calibrate_neighbors_pack_mode` does (official).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

UPSAMPLE_K = 3  # project: coarser points a finer point interpolates from (inverse-distance weights)
RADIUS_EPS = 1e-8  # official radius upsampling: w = 1 / (d^2 + eps), normalised by (sum w + eps)
CALIBRATION_KEEP = 0.8  # official: the neighbour limit keeps this share of the calibration neighbourhoods
CALIBRATION_SAMPLES = 2000  # official: calibration stops once every stage has counted more points


@dataclass
class PointPyramid:
    """Stage s: `points[s]` (N_s, 3); `neighbors[s]` (N_s, H) into stage s; for s < S-1,
    `pooling[s]` (N_{s+1}, H) into stage s (the strided convolution's neighbours) and `upsampling[s]` /
    `upsampling_weights[s]` (N_s, k) into stage s+1."""

    points: list[np.ndarray]
    neighbors: list[np.ndarray]
    pooling: list[np.ndarray]
    upsampling: list[np.ndarray]
    upsampling_weights: list[np.ndarray]


@dataclass
class NodePartition:
    """Each fine point belongs to its nearest node; a node's patch is its `points_per_node` nearest
    assigned points. `patches` (N_nodes, K) indices into the fine points padded with N, `sizes`
    (N_nodes,) the number of assigned points (before the cap), `valid` = sizes > min_node_size."""

    patches: np.ndarray
    sizes: np.ndarray
    valid: np.ndarray


def grid_subsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """The barycentre of the points in each occupied voxel of size `voxel`, in sorted voxel order."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3), np.float64)
    np.add.at(sums, inverse, points.astype(np.float64))
    return (sums / counts[:, None]).astype(np.float32)


def radius_neighbors(queries: np.ndarray, support: np.ndarray, radius: float, limit: int) -> np.ndarray:
    """(M, limit) indices of the at most `limit` nearest support points within `radius` of each query,
    nearest first, padded with len(support)."""
    if len(support) == 0 or len(queries) == 0:
        return np.full((len(queries), limit), len(support), np.int64)
    _, idx = cKDTree(support).query(queries, k=limit, distance_upper_bound=radius)
    return np.asarray(idx, np.int64).reshape(len(queries), limit)


def knn_interpolation(queries: np.ndarray, support: np.ndarray, k: int = UPSAMPLE_K) -> tuple[np.ndarray, np.ndarray]:
    """(M, k) indices of the k nearest support points of each query and their normalised
    inverse-distance weights (float32, rows sum to 1)."""
    k = min(k, len(support))
    dist, idx = cKDTree(support).query(queries, k=k)
    dist, idx = np.asarray(dist).reshape(len(queries), k), np.asarray(idx, np.int64).reshape(len(queries), k)
    weights = 1.0 / (dist + 1e-8)
    return idx, (weights / weights.sum(1, keepdims=True)).astype(np.float32)


def radius_interpolation(queries: np.ndarray, support: np.ndarray, radius: float, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, limit) indices of the support points within `radius` of each query (padded with
    len(support)) and their weights 1/(d^2 + eps) / (sum + eps), 0 on the padding (float32)."""
    idx = radius_neighbors(queries, support, radius, limit)
    return idx, radius_weights(queries, support, idx)


def radius_weights(queries: np.ndarray, support: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The official upsampling weights of the (M, H) neighbour table `idx` (len(support) = padding):
    1/(d^2 + eps), normalised by (sum + eps), 0 on the padding; float32 as vision3d computes them."""
    padded = np.concatenate([support, np.zeros((1, 3), np.float32)]).astype(np.float32)
    sq = ((queries.astype(np.float32)[:, None, :] - padded[idx]) ** 2).sum(-1)
    weights = (idx < len(support)).astype(np.float32) / (sq + np.float32(RADIUS_EPS))
    return (weights / (weights.sum(1, keepdims=True) + np.float32(RADIUS_EPS))).astype(np.float32)


def pyramid_levels(points: np.ndarray, num_stages: int, base_voxel: float) -> list[np.ndarray]:
    """Stage 0 = the input points, stage s > 0 = grid subsample at base_voxel * 2**s."""
    levels = [np.asarray(points, np.float32)]
    for s in range(1, num_stages):
        levels.append(grid_subsample(levels[-1], base_voxel * 2**s))
    return levels


def build_pyramid(
    points: np.ndarray, num_stages: int, base_voxel: float, radius_voxels: float, limits: Sequence[int], radius_upsampling: bool = False
) -> PointPyramid:
    """The stages of `pyramid_levels`; neighbours within base_voxel * radius_voxels * 2**s, at most
    limits[s]; the strided convolution into stage s+1 uses stage s's radius and limit; upsampling as in
    the module docstring."""
    levels = pyramid_levels(points, num_stages, base_voxel)
    radii = [base_voxel * radius_voxels * 2**s for s in range(num_stages)]
    neighbors = [radius_neighbors(p, p, r, n) for p, r, n in zip(levels, radii, limits)]
    pooling = [radius_neighbors(levels[s + 1], levels[s], radii[s], limits[s]) for s in range(num_stages - 1)]
    if radius_upsampling:
        ups = [radius_interpolation(levels[s], levels[s + 1], radii[s + 1], limits[s + 1]) for s in range(num_stages - 1)]
    else:
        ups = [knn_interpolation(levels[s], levels[s + 1]) for s in range(num_stages - 1)]
    return PointPyramid(levels, neighbors, pooling, [u[0] for u in ups], [u[1] for u in ups])


def calibrate_neighbor_limits(clouds: Iterable[np.ndarray], num_stages: int, base_voxel: float, radius_voxels: float) -> tuple[int, ...]:
    """Per-stage neighbour limits from training clouds, as vision3d's `calibrate_neighbors_pack_mode`:
    the histogram of every point's neighbour count per stage (counts up to the ball's capacity
    ceil(4/3 pi (radius_voxels + 1)^3), a count at the capacity itself left out), over clouds until
    every stage has counted more than CALIBRATION_SAMPLES points; the limit is how many counts lie
    below CALIBRATION_KEEP of the total."""
    capacity = int(np.ceil(4 / 3 * np.pi * (radius_voxels + 1) ** 3))
    hists = np.zeros((num_stages, capacity), np.int64)
    for points in clouds:
        levels = pyramid_levels(points, num_stages, base_voxel)
        for s, level in enumerate(levels):
            table = radius_neighbors(level, level, base_voxel * radius_voxels * 2**s, capacity)
            hists[s] += np.bincount((table < len(level)).sum(1), minlength=capacity)[:capacity]
        if hists.sum(1).min() > CALIBRATION_SAMPLES:
            break
    cum = np.cumsum(hists.T, axis=0)
    return tuple(int(n) for n in np.sum(cum < CALIBRATION_KEEP * cum[-1], axis=0))


def partition_to_nodes(points: np.ndarray, nodes: np.ndarray, per_node: int, min_size: int) -> NodePartition:
    """Assign every point to its nearest node and keep each node's `per_node` nearest assigned points."""
    n = len(points)
    owner_dist, owner = cKDTree(nodes).query(points, k=1)
    order = np.lexsort((np.arange(n), owner_dist, owner))  # by node, then distance, then index
    sorted_owner = owner[order]
    sizes = np.bincount(owner, minlength=len(nodes))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    rank = np.arange(n) - starts[sorted_owner]
    keep = rank < per_node
    patches = np.full((len(nodes), per_node), n, np.int64)
    patches[sorted_owner[keep], rank[keep]] = order[keep]
    return NodePartition(patches, sizes.astype(np.int64), sizes > min_size)
