"""Building sample clouds: back-projecting frames, fusing them in an anchor camera, voxel downsampling
with colour averaging, frustum crops and the seeded cap on the number of points."""

from __future__ import annotations

import functools

import numpy as np
import pyarrow as pa

from ..geometry import invert, pixel_index, project, seed_for
from .config import PrepareConfig


@functools.lru_cache(maxsize=8)
def _pixel_offsets(cx: float, cy: float, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """u - cx and v - cy of every pixel (flat, row-major, float64)."""
    rows, cols = np.indices((height, width)).reshape(2, -1)
    return cols - cx, rows - cy


def frame_cloud(frame, max_depth: float, T: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Points (Nx3 float32, in the camera frame or moved by the 4x4 `T`) and colours (uint8) of a
    LoadedFrame's valid depth pixels in row-major pixel order: the very values of `geometry.backproject`
    followed by `geometry.transform`, with the pixel offsets computed once per camera and the
    coordinates kept as contiguous columns (the points are a transposed 3xN array)."""
    depth, K = frame.frame.depth_m, frame.frame.K
    valid = depth > 0
    valid &= depth < max_depth  # also drops NaN; +inf fails it too
    flat = np.flatnonzero(valid)
    z = depth.reshape(-1)[flat].astype(np.float64)
    du, dv = _pixel_offsets(float(K[0, 2]), float(K[1, 2]), *depth.shape)
    camera = np.empty((3, len(flat)), np.float32)
    camera[0], camera[1], camera[2] = du[flat] * z / K[0, 0], dv[flat] * z / K[1, 1], z
    colours = np.take(frame.frame.image.reshape(-1, 3), flat, axis=0)
    if T is None:
        return camera.T, colours
    columns, moved = camera.astype(np.float64), np.empty_like(camera)
    row, term = np.empty(len(flat)), np.empty(len(flat))
    for k in range(3):  # R x + t row by row, in the order `geometry.transform` adds them
        np.multiply(columns[0], T[k, 0], out=row)
        for j in (1, 2):
            row += np.multiply(columns[j], T[k, j], out=term)
        row += T[k, 3]
        moved[k] = row
    return moved.T, colours


class VoxelGrid:
    """Voxel downsampling with colour averaging, one point per occupied voxel at the mean position
    and mean colour of the points that fell in it, accumulated frame by frame.

    Voxels are cells of a grid anchored at the origin of the points' frame, so frames added one at
    a time give exactly the result of downsampling their union at once (Open3D's voxel_down_sample
    anchors its grid at each cloud's minimum, so per-frame results could not be merged exactly)
    while only per-voxel sums are kept in memory. Per frame: one hash of the voxel keys
    (Arrow's `dictionary_encode`) and one `np.bincount` per coordinate and colour channel over contiguous
    float64 weights; sums are float64, so colour sums are exact and voxels come in the order of their
    first point.
    """

    HALF_RANGE = 1 << 20  # voxel indices per axis: +-2^20 (+-15.7 km at 1.5 cm)

    def __init__(self, voxel: float):
        self.voxel = float(voxel)
        self._keys: list[np.ndarray] = []
        self._sums: list[np.ndarray] = []  # per added chunk: 7 x voxels (x, y, z, r, g, b sums and counts)

    @staticmethod
    def _reduce(keys: np.ndarray, columns) -> tuple[np.ndarray, np.ndarray]:
        """Unique keys in order of first occurrence, and per key the sums of each column (plus a count
        row when `columns` has 6 rows)."""
        encoded = pa.array(keys).dictionary_encode()  # hashing, in order of first occurrence: faster than np.unique's sort
        inverse, unique = encoded.indices.to_numpy(), encoded.dictionary.to_numpy()
        sums = np.empty((7, len(unique)))
        for k, column in enumerate(columns):
            sums[k] = np.bincount(inverse, np.ascontiguousarray(column, np.float64), len(unique))
        if len(columns) == 6:
            sums[6] = np.bincount(inverse, minlength=len(unique))
        return unique, sums

    def add(self, points: np.ndarray, colours: np.ndarray) -> None:
        """Accumulate points (Nx3, metres) and their colours (Nx3 uint8)."""
        if len(points) == 0:
            return
        columns = [np.asarray(points[:, k], np.float64) for k in range(3)]
        keys = np.zeros(len(points), np.int64)
        cell = np.empty(len(points))
        for column in columns:  # key = (ix << 42) | (iy << 21) | iz of the voxel indices offset by HALF_RANGE
            np.divide(column, self.voxel, out=cell)
            np.floor(cell, out=cell)
            if max(-cell.min(), cell.max()) >= self.HALF_RANGE:
                raise ValueError(f"points lie farther than {self.HALF_RANGE * self.voxel:.0f} m from the origin of their frame")
            keys <<= 21
            keys |= cell.astype(np.int64) + self.HALF_RANGE
        unique, sums = self._reduce(keys, [*columns, *np.asarray(colours).T])
        self._keys.append(unique)
        self._sums.append(sums)

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean position (float32) and mean colour (uint8) per occupied voxel, in order of first occupation."""
        if not self._keys:
            return np.empty((0, 3), np.float32), np.empty((0, 3), np.uint8)
        if len(self._keys) == 1:
            sums = self._sums[0]
        else:
            _, sums = self._reduce(np.concatenate(self._keys), np.concatenate(self._sums, axis=1))
        mean = (sums[:6] / sums[6]).T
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
        points, rgb = frame_cloud(frame, config.max_depth, T_anchor_world @ frame.frame.T_world_cam)
        raw += len(points)
        grid.add(points, rgb)
        fused.append(frame.ref.frame)
    points, rgb = grid.result()
    return points, rgb, {"fused_frames": fused, "raw_points": int(raw)}
