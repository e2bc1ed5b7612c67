"""Registering a depth map to a colour camera: depth pixels back-projected with the depth camera's
intrinsics, moved by the depth-to-colour extrinsic, and z-buffered into the colour grid (nearest wins).

7-Scenes needs it with two intrinsics and an identity extrinsic; ScanNet with its `intrinsic_depth`,
`intrinsic_color` and `extrinsic_depth`/`extrinsic_color` files.

When the extrinsic has no translation (7-Scenes, and ScanNet's usual identity extrinsics) where a depth
pixel lands does not depend on its depth, so the pixel map is computed once per camera pair and cached;
each frame then costs one scatter instead of a back-projection and a projection.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..geometry import backproject, nearest_per_pixel, pixel_index, project, transform, zbuffer


def _scatter_nearest(flat: np.ndarray, z: np.ndarray, width: int, height: int) -> np.ndarray:
    buf = nearest_per_pixel(flat, z, width * height)
    buf[~np.isfinite(buf)] = 0
    return buf.reshape(height, width)


@lru_cache(maxsize=8)
def _rotation_map(key: bytes, shape: tuple[int, int], width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """For every depth pixel: its colour-grid flat index (-1 outside) and the factor z_colour / z_depth."""
    K_depth, K_colour, R = np.frombuffer(key, np.float64).reshape(3, 3, 3)
    rows, cols = np.indices(shape).reshape(2, -1)
    rays = np.stack([(cols - K_depth[0, 2]) / K_depth[0, 0], (rows - K_depth[1, 2]) / K_depth[1, 1], np.ones(cols.size)], 1) @ R.T
    uv, z = project(rays, K_colour)
    col, row, inside = pixel_index(uv, width, height)
    flat = np.where(inside & (z > 0), row * width + col, -1)
    return flat, z.astype(np.float32)


def register_depth(
    depth_m: np.ndarray,
    K_depth: np.ndarray,
    K_colour: np.ndarray,
    width: int,
    height: int,
    T_colour_from_depth: np.ndarray | None = None,
) -> np.ndarray:
    """Depth (metres, 0 = missing) seen from the colour camera on its width x height grid.

    Pixels no depth sample reaches stay 0; where several land on one pixel the nearest wins, so
    foreground edges are not mixed with the background behind them.
    """
    T = np.eye(4) if T_colour_from_depth is None else np.asarray(T_colour_from_depth, np.float64)
    if np.allclose(T[:3, 3], 0.0):
        key = np.stack([np.asarray(K_depth, np.float64), np.asarray(K_colour, np.float64), T[:3, :3]]).tobytes()
        flat, factor = _rotation_map(key, depth_m.shape, width, height)
        z = depth_m.reshape(-1) * factor
        keep = (flat >= 0) & (z > 0) & np.isfinite(z)
        return _scatter_nearest(flat[keep], z[keep], width, height)
    return register_depth_by_points(depth_m, K_depth, K_colour, width, height, T)


def register_depth_by_points(depth_m: np.ndarray, K_depth: np.ndarray, K_colour: np.ndarray, width: int, height: int, T_colour_from_depth: np.ndarray) -> np.ndarray:
    """The general case: back-project, transform, z-buffer (works for any rigid extrinsic)."""
    points, _ = backproject(depth_m, np.asarray(K_depth, np.float64))
    points = transform(np.asarray(T_colour_from_depth, np.float64), points)
    registered = zbuffer(points, np.asarray(K_colour, np.float64), width, height)
    registered[~np.isfinite(registered)] = 0
    return registered.astype(np.float32)
