"""3D segments of a cloud by fusing the 2D segments of the frames it was built from (the SAM3D approach).

Algorithm (`fuse_segments`):

1. Label transfer. For every contributing frame, the cloud's points are moved into that frame's camera
   (`T_cam_from_cloud = inv(T_world_cam) @ T_world_cloud`) and projected; a point takes the 2D label of
   the pixel it lands on when it is visible there (`geometry.visible_points`: in the image, in front of
   the camera, and not more than `abs_tol + rel_tol * z` behind the frame's own depth, or behind the
   z-buffer of the cloud itself, splatted by `splat_radius` pixels, where the frame has no depth).
   This is the exact dual of back-projecting the frame's labelled depth pixels into the cloud's frame and
   giving each to the cloud point it lands on; it labels each point without a nearest-neighbour search.
   A frame with no depth image but with the points its own range sensor measured (`sensor_points`:
   KITTI, where every fused scan j is a frame with scan j's points and camera j's colour image) labels
   only the cloud points that scan saw: the scan's points are z-buffered into camera j (splatted by
   `splat_radius`), and a cloud point takes the label of its pixel in image j when it lies within
   `abs_tol + rel_tol * z` of that surface, in front or behind. This is the LiDAR analogue of the depth
   test above (scan j is frame j's depth). We do not let every cloud point visible in camera j vote:
   the cloud fuses 2k+1 scans, so behind the sparse, splatted z-buffer of a near object the points of
   other scans show through the gaps and would take the near object's label; restricting each image to
   its own scan's points (which the camera, 0.27 m from the LiDAR, sees from almost the same place)
   removes that, and the other scans' images label the rest. A frame with neither depth nor sensor
   points falls back to the cloud's own z-buffer. Each (frame, 2D label) pair becomes a *fragment*: a
   set of cloud points.
   The cloud is voxel-downsampled, so a point is a voxel and a fragment is a set of voxel votes.
2. Bidirectional merging. Two fragments of different frames are compared only where both frames saw
   labelled points: with `shared` their common points, `ratio_a = shared / |a ∩ labelled in b's frame|`
   and `ratio_b = shared / |b ∩ labelled in a's frame|`; they are merge candidates when both ratios
   reach `merge_ratio` (the segments share most of their co-visible voxels, in both directions) and
   `shared >= min_shared`. Candidates are merged greedily, best `min(ratio_a, ratio_b)` first
   (union-find); a merge that would put two fragments of the same frame into one 3D segment is refused
   (the 2D segmenter said they are different regions).
3. Voting. Every point gets the merged segment that most frames voted for; points no frame labelled,
   and segments with fewer than `min_points` points, get -1. Ids are renumbered 0..N-1 by size.

Cost: one projection and z-buffer per frame (O(points) each) plus sparse products over
points x fragments; frames can be thinned to `max_frames` evenly spaced ones first (`select_frames`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..geometry import pixel_index, project, transform, visible_points, zbuffer


@dataclass(frozen=True)
class FusionConfig:
    """Parameters of `fuse_segments` (see the module docstring)."""

    max_frames: int = 12
    merge_ratio: float = 0.5
    min_shared: int = 20
    min_points: int = 100
    splat_radius: int = 2
    rel_tol: float = 0.03
    abs_tol: float = 0.03

    def __post_init__(self) -> None:
        if not 0 < self.merge_ratio <= 1:
            raise ValueError(f"merge_ratio must lie in (0, 1], got {self.merge_ratio}")
        if self.max_frames < 1 or self.min_points < 1 or self.min_shared < 1 or self.splat_radius < 0:
            raise ValueError(f"invalid fusion config {self}")


@dataclass
class LabelledView:
    """A frame's 2D labels (HxW, 0 = none) with its camera: K, the pose mapping cloud points into it, its
    depth in metres (registered to the labels, 0 = missing) or None, and, for a frame without depth,
    the points its own sensor measured in cloud coordinates (a LiDAR scan) or None."""

    labels: np.ndarray
    K: np.ndarray
    T_cam_from_cloud: np.ndarray
    depth_m: np.ndarray | None = None
    sensor_points: np.ndarray | None = None


def select_frames(n_frames: int, max_frames: int) -> list[int]:
    """Indices of at most `max_frames` evenly spaced frames out of `n_frames` (first and last kept)."""
    if n_frames <= max_frames:
        return list(range(n_frames))
    return sorted(set(np.linspace(0, n_frames - 1, max_frames).round().astype(int).tolist()))


def measured_points(points_cam: np.ndarray, sensor_cam: np.ndarray, K: np.ndarray, width: int, height: int, config: FusionConfig) -> np.ndarray:
    """Mask of the points (camera coordinates) that lie on the surface the sensor's own points make in
    this camera: within `abs_tol + rel_tol * z` of their splatted z-buffer, on either side."""
    surface = zbuffer(sensor_cam[sensor_cam[:, 2] > 0], K, width, height, config.splat_radius)
    uv, z = project(points_cam, K)
    col, row, inside = pixel_index(uv, width, height)
    found = np.zeros(len(points_cam), bool)
    idx = np.nonzero(inside & (z > 0))[0]
    found[idx] = np.abs(z[idx] - surface[row[idx], col[idx]]) <= config.abs_tol + config.rel_tol * z[idx]
    return found


def transfer_labels(points: np.ndarray, view: LabelledView, config: FusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the cloud points visible in the view that land on a labelled pixel, and those labels."""
    h, w = view.labels.shape
    cam = transform(view.T_cam_from_cloud, points.astype(np.float64))
    if view.depth_m is None and view.sensor_points is not None:
        vis = np.nonzero(measured_points(cam, transform(view.T_cam_from_cloud, view.sensor_points.astype(np.float64)), view.K, w, h, config))[0]
    else:
        vis = np.nonzero(
            visible_points(cam, view.K, w, h, view.depth_m, config.splat_radius, config.rel_tol, config.abs_tol)
        )[0]
    col, row, _ = pixel_index(project(cam[vis], view.K)[0], w, h)
    labels = view.labels[row, col].astype(np.int64)
    keep = labels > 0
    return vis[keep], labels[keep]


def fuse_segments(points: np.ndarray, views: Sequence[LabelledView], config: FusionConfig | None = None) -> np.ndarray:
    """Segment id per cloud point (int32, -1 = none) fused from the views' 2D labels."""
    config = config or FusionConfig()
    n = len(points)
    rows, cols, frame_of = [], [], []
    for f, view in enumerate(views):
        idx, labels = transfer_labels(points, view, config)
        present = np.bincount(labels, minlength=1) > 0
        compact = np.cumsum(present) - 1  # label -> fragment index within this frame
        rows.append(idx)
        cols.append(len(frame_of) + compact[labels])
        frame_of.extend([f] * int(present.sum()))
    if not frame_of:
        return np.full(n, -1, np.int32)
    frame_of = np.asarray(frame_of)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    members = sp.csr_matrix((np.ones(len(rows), np.float32), (rows, cols)), shape=(n, len(frame_of)))
    frame_onehot = sp.csr_matrix((np.ones(len(frame_of), np.float32), (np.arange(len(frame_of)), frame_of)), shape=(len(frame_of), len(views)))
    labelled = (members @ frame_onehot).astype(bool).astype(np.float32)  # points x frames
    group = _merge_fragments(members, labelled, frame_of, config)
    return _vote(members, group, config.min_points)


def _merge_fragments(members: sp.csr_matrix, labelled: sp.csr_matrix, frame_of: np.ndarray, config: FusionConfig) -> np.ndarray:
    """Merged-segment index of every fragment (see step 2 of the module docstring)."""
    shared = sp.triu(members.T @ members, k=1).tocoo()
    covered = (members.T @ labelled).toarray()  # fragments x frames: |a ∩ labelled in frame f|
    a, b, inter = shared.row, shared.col, shared.data
    fa, fb = frame_of[a], frame_of[b]
    other = fa != fb
    a, b, inter, fa, fb = a[other], b[other], inter[other], fa[other], fb[other]
    ratio_a = inter / np.maximum(covered[a, fb], 1)
    ratio_b = inter / np.maximum(covered[b, fa], 1)
    score = np.minimum(ratio_a, ratio_b)
    ok = (score >= config.merge_ratio) & (inter >= config.min_shared)
    order = np.argsort(-score[ok], kind="stable")
    parent = np.arange(len(frame_of))
    frames = [1 << int(f) for f in frame_of]  # frames present in each root's group, as a bit set

    def root(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for x, y in zip(a[ok][order], b[ok][order]):
        rx, ry = root(int(x)), root(int(y))
        if rx != ry and not frames[rx] & frames[ry]:
            parent[ry] = rx
            frames[rx] |= frames[ry]
    roots = np.array([root(k) for k in range(len(frame_of))])
    return np.unique(roots, return_inverse=True)[1]


def _vote(members: sp.csr_matrix, group: np.ndarray, min_points: int) -> np.ndarray:
    """Per point, the group most of its frames voted for; small groups and unvoted points -> -1; ids by size."""
    n_groups = int(group.max()) + 1
    to_group = sp.csr_matrix((np.ones(len(group), np.float32), (np.arange(len(group)), group)), shape=(len(group), n_groups))
    votes = (members @ to_group).tocoo()
    order = np.lexsort((votes.col, -votes.data, votes.row))  # per point: most votes first, ties to the lower id
    first = np.ones(len(order), bool)
    first[1:] = votes.row[order][1:] != votes.row[order][:-1]
    seg = np.full(members.shape[0], -1, np.int64)
    seg[votes.row[order][first]] = votes.col[order][first]
    sizes = np.bincount(seg[seg >= 0], minlength=n_groups)
    keep = np.nonzero(sizes >= min_points)[0]
    keep = keep[np.argsort(-sizes[keep], kind="stable")]
    remap = np.full(n_groups, -1, np.int64)
    remap[keep] = np.arange(len(keep))
    out = np.full(len(seg), -1, np.int32)
    out[seg >= 0] = remap[seg[seg >= 0]]
    return out
