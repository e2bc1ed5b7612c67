"""Building sample clouds: back-projecting frames, fusing them in an anchor camera, voxel downsampling
with colour averaging, frustum crops and the seeded cap on the number of points."""

from __future__ import annotations

import numpy as np

from ..geometry import backproject, invert, pixel_index, project, seed_for, transform
from .config import PrepareConfig


def frame_cloud(frame, max_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (float32) and colours (uint8) of a LoadedFrame's valid depth pixels."""
    points, uv = backproject(frame.frame.depth_m, frame.frame.K, max_depth)
    cols, rows = uv[:, 0].astype(np.int64), uv[:, 1].astype(np.int64)
    return points, frame.frame.image[rows, cols]


class VoxelGrid:
    """Voxel downsampling with colour averaging, one point per occupied voxel at the mean position
    and mean colour of the points that fell in it, accumulated frame by frame.

    Voxels are cells of a grid anchored at the origin of the points' frame, so frames added one at
    a time give exactly the result of downsampling their union at once (Open3D's voxel_down_sample
    anchors its grid at each cloud's minimum, so per-frame results could not be merged exactly)
    while only per-voxel sums are kept in memory.
    """

    HALF_RANGE = 1 << 20  # voxel indices per axis: +-2^20 (+-15.7 km at 1.5 cm)

    def __init__(self, voxel: float):
        self.voxel = float(voxel)
        self._keys: list[np.ndarray] = []
        self._sums: list[np.ndarray] = []

    def _reduce(self, keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import pandas as pd

        inverse, unique = pd.factorize(keys)  # hashing: twice as fast as np.unique's sort
        sums = np.stack([np.bincount(inverse, values[:, k], len(unique)) for k in range(values.shape[1])], axis=1)
        return unique, sums

    def add(self, points: np.ndarray, colours: np.ndarray) -> None:
        """Accumulate points (Nx3, metres) and their colours (Nx3 uint8)."""
        if len(points) == 0:
            return
        index = np.floor(np.asarray(points, np.float64) / self.voxel).astype(np.int64)
        if np.abs(index).max() >= self.HALF_RANGE:
            raise ValueError(f"points lie farther than {self.HALF_RANGE * self.voxel:.0f} m from the origin of their frame")
        index += self.HALF_RANGE
        keys = (index[:, 0] << 42) | (index[:, 1] << 21) | index[:, 2]
        values = np.concatenate([points, colours, np.ones((len(points), 1))], axis=1, dtype=np.float64)
        unique, sums = self._reduce(keys, values)
        self._keys.append(unique)
        self._sums.append(sums)

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean position (float32) and mean colour (uint8) per occupied voxel, in order of first occupation."""
        if not self._keys:
            return np.empty((0, 3), np.float32), np.empty((0, 3), np.uint8)
        if len(self._keys) == 1:
            sums = self._sums[0]
        else:
            _, sums = self._reduce(np.concatenate(self._keys), np.concatenate(self._sums))
        mean = sums[:, :6] / sums[:, 6:]
        return mean[:, :3].astype(np.float32), np.clip(np.round(mean[:, 3:]), 0, 255).astype(np.uint8)


def voxel_downsample(points: np.ndarray, colours: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel at the mean position and mean colour of the points in it."""
    grid = VoxelGrid(voxel)
    grid.add(points, colours)
    return grid.result()


def cap_points(points: np.ndarray, colours: np.ndarray, max_points: int, cloud_id: str, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """At most `max_points` points by a uniform subsample seeded from the cloud's id (order kept);
    also returns the kept indices, or None when nothing was dropped."""
    if len(points) <= max_points:
        return points, colours, None
    rng = np.random.default_rng(seed_for(cloud_id, seed))
    keep = np.sort(rng.choice(len(points), max_points, replace=False))
    return points[keep], colours[keep], keep


def in_frustum(points_cam: np.ndarray, K: np.ndarray, width: int, height: int, max_depth: float, margin_px: float = 0.0) -> np.ndarray:
    """Points in front of the camera, nearer than `max_depth`, projecting inside the image grown by `margin_px`."""
    uv, z = project(points_cam, K)
    m = int(np.ceil(margin_px))
    col, row, inside = pixel_index(uv + m, width + 2 * m, height + 2 * m)
    return inside & (z > 0) & (z <= max_depth)


def fuse_depth_frames(frames: list, anchor: int, config: PrepareConfig) -> tuple[np.ndarray, np.ndarray, dict]:
    """Fuse the depth of LoadedFrames in the camera of `frames[anchor]`, voxel-downsampled (exactly
    as downsampling the union at once, one frame in memory at a time)."""
    T_anchor_world = invert(frames[anchor].frame.T_world_cam)
    grid, fused, raw = VoxelGrid(config.voxel), [], 0
    for frame in frames:
        if frame.frame.depth_m is None:
            continue
        points, rgb = frame_cloud(frame, config.max_depth)
        raw += len(points)
        grid.add(transform(T_anchor_world @ frame.frame.T_world_cam, points), rgb)
        fused.append(frame.ref.frame)
    points, rgb = grid.result()
    return points, rgb, {"fused_frames": fused, "raw_points": int(raw)}
