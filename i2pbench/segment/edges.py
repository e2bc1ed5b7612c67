"""GT heterogeneous edges E_I2P(i, j) = IoU(I_i, pi(P_j | T_gt)) between 2D and 3D segments.

`project_segments` draws the 3D segments into the image under a pose: only points that pass
`geometry.visible_points` (in front, inside, not hidden by nearer points or by the image's own depth)
count; each covers a square of half-size `splat_radius` pixels where the nearest point wins (a z-aware
splat), and pixels still empty take the label of the nearest drawn pixel within `fill_radius` pixels,
so sparse clouds (LiDAR) give filled masks. `segment_edges` intersects that map with the 2D label map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..geometry import nearest_point_per_pixel, transform, visible_points
from ..sample import edges_array


@dataclass(frozen=True)
class EdgeConfig:
    """Projection of 3D segments for the edges (see the module docstring); tolerances as in
    `geometry.visible_points`."""

    splat_radius: int = 2
    fill_radius: int = 4
    rel_tol: float = 0.03
    abs_tol: float = 0.03

    def __post_init__(self) -> None:
        if self.splat_radius < 0 or self.fill_radius < 0:
            raise ValueError(f"splat_radius and fill_radius must be >= 0, got {self.splat_radius}, {self.fill_radius}")


def project_segments(
    points: np.ndarray,
    seg3d: np.ndarray,
    T_cam_from_cloud: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    depth_m: np.ndarray | None = None,
    config: EdgeConfig | None = None,
) -> np.ndarray:
    """HxW int32 map of the 3D segment seen at each pixel under the pose (-1 = none)."""
    config = config or EdgeConfig()
    cam = transform(T_cam_from_cloud, points.astype(np.float64))
    visible = visible_points(cam, K, width, height, depth_m, config.splat_radius, config.rel_tol, config.abs_tol)
    idx = np.nonzero(visible & (seg3d >= 0))[0]
    out = np.full((height, width), -1, np.int32)
    if len(idx) == 0:
        return out
    _, nearest = nearest_point_per_pixel(cam[idx], K, width, height, config.splat_radius)
    drawn = nearest >= 0
    out[drawn] = seg3d[idx[nearest[drawn]]]
    if config.fill_radius > 0 and drawn.any() and not drawn.all():
        distance, (near_r, near_c) = ndimage.distance_transform_edt(~drawn, return_indices=True)
        fill = ~drawn & (distance <= config.fill_radius)
        out[fill] = out[near_r[fill], near_c[fill]]
    return out


def segment_edges(seg2d: np.ndarray, projected: np.ndarray) -> np.ndarray:
    """Edges (structured EDGE_DTYPE: i = 2D id, j = 3D id, iou) of every pair whose IoU is above 0, sorted
    by (i, j). `projected` is the map from `project_segments`."""
    n2 = int(seg2d.max()) + 1
    n3 = int(projected.max()) + 2  # -1 -> 0
    joint = np.bincount(seg2d.ravel().astype(np.int64) * n3 + (projected.ravel().astype(np.int64) + 1), minlength=n2 * n3)
    joint = joint.reshape(n2, n3)
    area2, area3 = joint.sum(axis=1), joint.sum(axis=0)
    i, j = np.nonzero(joint[1:, 1:])
    inter = joint[1:, 1:][i, j]
    iou = inter / (area2[i + 1] + area3[j + 1] - inter)
    return edges_array(i + 1, j, iou.astype(np.float32))


def compute_edges(
    seg2d: np.ndarray,
    points: np.ndarray,
    seg3d: np.ndarray,
    T_cam_from_cloud: np.ndarray,
    K: np.ndarray,
    depth_m: np.ndarray | None = None,
    config: EdgeConfig | None = None,
) -> np.ndarray:
    """GT edges of a sample's segments under its pose (see the module docstring)."""
    h, w = seg2d.shape
    projected = project_segments(points, seg3d, T_cam_from_cloud, K, w, h, depth_m, config)
    return segment_edges(seg2d, projected)


