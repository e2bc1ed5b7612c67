"""Ground truth for training, from the image's own depth and the GT pose (MATR's rule).

Fine: back-project every depth pixel up to `depth_limit`, move the cloud into the camera with the GT
pose, take mutual nearest neighbours in 3D and keep the pairs closer than `radius_3d` in 3D and
`radius_2d` between the pixel and the point's projection.

Coarse: a pixel of an image patch overlaps a node when some point of the node's patch lies within
both radii of it; a point of a node overlaps an image patch when some patch pixel lies within both
radii of it. The image-side overlap of (patch, node) is the share of the patch's depth pixels that
overlap the node, the point-side overlap the share of the node's patch points that overlap the image
patch. (MATR tests only the nearest point of the node in 3D against both radii; "some point within
both" differs only where that nearest point fails the 2D test and another passes.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from i2pbench.geometry import project, transform

from .pointcloud import NodePartition


@dataclass
class MatchGeometry:
    """Per pixel of the (H, W) model-input image: camera-frame point of its depth (`pixel_valid` where
    0 < depth < limit) and (u, v); per cloud point: its camera-frame position and projection."""

    pixel_xyz: np.ndarray  # (H*W, 3) float64
    pixel_valid: np.ndarray  # (H*W,) bool
    pixel_uv: np.ndarray  # (H*W, 2) float64
    point_xyz: np.ndarray  # (N, 3) float64
    point_uv: np.ndarray  # (N, 2) float64, inf behind the camera

    @classmethod
    def from_depth(cls, depth_m: np.ndarray, K: np.ndarray, points: np.ndarray, T_cam_from_cloud: np.ndarray, depth_limit: float) -> "MatchGeometry":
        h, w = depth_m.shape
        v, u = np.mgrid[0:h, 0:w]
        uv = np.stack([u.reshape(-1), v.reshape(-1)], 1).astype(np.float64)
        z = depth_m.reshape(-1).astype(np.float64)
        valid = (z > 0) & np.isfinite(z) & (z < depth_limit)
        z = np.where(valid, z, 0.0)
        xyz = np.stack([(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1], z], 1)
        cam = transform(T_cam_from_cloud, np.asarray(points, np.float64))
        point_uv, _ = project(cam, K)
        return cls(xyz, valid, uv, cam, point_uv)

    def close_2d(self, pixels: np.ndarray, points: np.ndarray, radius_2d: float) -> np.ndarray:
        """Whether each (pixel, point) pair lies within radius_2d in the image."""
        with np.errstate(invalid="ignore"):
            return np.linalg.norm(self.pixel_uv[pixels] - self.point_uv[points], axis=1) < radius_2d


def fine_matches(geo: MatchGeometry, radius_3d: float, radius_2d: float) -> tuple[np.ndarray, np.ndarray]:
    """(pixel flat indices, point indices) of the GT pixel-point matches (module docstring)."""
    pixels = np.flatnonzero(geo.pixel_valid)
    empty = np.zeros(0, np.int64)
    if len(pixels) == 0 or len(geo.point_xyz) == 0:
        return empty, empty
    dist, nearest_point = cKDTree(geo.point_xyz).query(geo.pixel_xyz[pixels], k=1)
    _, nearest_pixel = cKDTree(geo.pixel_xyz[pixels]).query(geo.point_xyz, k=1)
    mutual = nearest_pixel[nearest_point] == np.arange(len(pixels))
    keep = mutual & (dist < radius_3d)
    keep[keep] = geo.close_2d(pixels[keep], nearest_point[keep], radius_2d)
    return pixels[keep].astype(np.int64), nearest_point[keep].astype(np.int64)


@dataclass
class CoarseTruth:
    """Overlapping (patch, node) pairs: patch indices over all levels (level by level), node indices,
    and the image- and point-side overlaps in (0, 1]."""

    patches: np.ndarray
    nodes: np.ndarray
    image_overlap: np.ndarray
    point_overlap: np.ndarray


def close_pairs(geo: MatchGeometry, pixels: np.ndarray, radius_3d: float, radius_2d: float) -> tuple[np.ndarray, np.ndarray]:
    """Every (pixel, point) pair, pixels among `pixels` with depth, within both radii."""
    pixels = pixels[geo.pixel_valid[pixels]]
    empty = np.zeros(0, np.int64)
    if len(pixels) == 0 or len(geo.point_xyz) == 0:
        return empty, empty
    found = cKDTree(geo.point_xyz).query_ball_point(geo.pixel_xyz[pixels], radius_3d)
    counts = np.array([len(f) for f in found], np.int64)
    pix = np.repeat(pixels, counts)
    pts = np.fromiter((j for f in found for j in f), np.int64, int(counts.sum()))
    keep = geo.close_2d(pix, pts, radius_2d)
    return pix[keep], pts[keep]


def coarse_overlaps(geo: MatchGeometry, patch_tables: list[np.ndarray], partition: NodePartition, radius_3d: float, radius_2d: float) -> CoarseTruth:
    """Image- and point-side overlaps of every overlapping (patch, node) pair (module docstring);
    nodes that are not `partition.valid` and patches without depth get none."""
    n_points, n_nodes, n_pixels = len(geo.point_xyz), len(partition.sizes), len(geo.pixel_valid)
    node_of = np.full(n_points + 1, -1, np.int64)  # the last slot takes the patches' padding
    valid_nodes = np.flatnonzero(partition.valid)
    valid_patches = partition.patches[valid_nodes]
    node_of[valid_patches.reshape(-1)] = np.repeat(valid_nodes, valid_patches.shape[1])
    node_of = node_of[:n_points]
    node_count = (partition.patches < n_points).sum(1)

    all_pixels = np.unique(np.concatenate([t.reshape(-1) for t in patch_tables]))
    pix, pts = close_pairs(geo, all_pixels, radius_3d, radius_2d)
    node = node_of[pts]
    pix, pts, node = pix[node >= 0], pts[node >= 0], node[node >= 0]

    out, offset = [], 0
    for table in patch_tables:
        patch_of = np.full(n_pixels, -1, np.int64)
        patch_of[table.reshape(-1)] = np.repeat(np.arange(len(table)), table.shape[1])
        depth_count = geo.pixel_valid[table].sum(1)
        patch = patch_of[pix]
        inside = patch >= 0
        pair = patch[inside] * n_nodes + node[inside]
        # image side: distinct (pair, pixel); point side: distinct (pair, point); counted per pair
        pair_img, img_n = np.unique(np.unique(pair * n_pixels + pix[inside]) // n_pixels, return_counts=True)
        pair_pcd, pcd_n = np.unique(np.unique(pair * n_points + pts[inside]) // n_points, return_counts=True)
        # every pair appears on both sides (one close (pixel, point) pair counts on each)
        p, nd = pair_img // n_nodes, pair_img % n_nodes
        out.append((p + offset, nd, img_n / depth_count[p], pcd_n[np.searchsorted(pair_pcd, pair_img)] / node_count[nd]))
        offset += len(table)
    cat = [np.concatenate([o[k] for o in out]) if out else np.zeros(0) for k in range(4)]
    return CoarseTruth(cat[0].astype(np.int64), cat[1].astype(np.int64), cat[2].astype(np.float32), cat[3].astype(np.float32))
