"""Ray-cast sensors on a `SynthScene`: pinhole cameras (colour, depth, object ids) and a spinning LiDAR.

Pinhole rays pass through pixel centres (u = column, v = row, as in `i2pbench.geometry`), bent by
the lens distortion when the camera has one; depth is the z coordinate in the camera frame (not the
ray length). The LiDAR casts one ray per beam and
azimuth step from the sensor origin (no motion during a turn) and returns hits within its range.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from .scene import SynthScene


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics and image size of a rendered camera, with optional OpenCV lens distortion
    (k1, k2, p1, p2, k3): pixel (u, v) then sees the ray whose distorted projection is (u, v)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, float, float, float, float] | None = None

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @cached_property
    def rays(self) -> np.ndarray:
        """(H*W, 3) camera-frame ray directions with z = 1, row-major over pixels."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        if self.distortion is None:
            x, y = (u.ravel() - self.cx) / self.fx, (v.ravel() - self.cy) / self.fy
        else:
            pixels = np.stack([u.ravel(), v.ravel()], axis=1)[:, None]
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
            x, y = cv2.undistortPoints(pixels, self.K, np.array(self.distortion), None, None, criteria=criteria)[:, 0].T
        return np.stack([x, y, np.ones(x.size)], axis=1).astype(np.float32)


@dataclass
class View:
    """One rendered camera frame: z-depth in metres (0 where nothing was hit), RGB and object ids."""

    depth: np.ndarray
    ids: np.ndarray
    rgb: np.ndarray | None = None


def rotate(vectors: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N,3) vectors rotated by R, via einsum (a BLAS matmul is slow on shared, oversubscribed cores)."""
    return np.einsum("ij,kj->ik", vectors, R.astype(vectors.dtype))


def render_view(scene: SynthScene, camera: PinholeCamera, T_world_cam: np.ndarray, ambient: float, colour: bool = True) -> View:
    """Render depth, object ids and (when `colour`) the shaded RGB image seen from `T_world_cam`."""
    directions = rotate(camera.rays, T_world_cam[:3, :3])
    origin = T_world_cam[:3, 3].astype(np.float32)
    t, ids, normals = scene.cast(origin[None], directions)
    depth = np.where(np.isfinite(t), t, np.float32(0))  # the z-component of each ray is 1 in the camera
    shape = (camera.height, camera.width)
    rgb = None
    if colour:
        points = origin + directions * depth[:, None]
        rgb = scene.colour(points, normals, ids, directions, ambient).reshape(*shape, 3)
    return View(depth.reshape(shape), ids.reshape(shape), rgb)


def hdl64_elevations() -> np.ndarray:
    """64 beam elevations in degrees, HDL-64E-like: an upper block of 32 beams from +2.0 to -8.33 and
    a lower block of 32 from -8.83 to -24.8."""
    return np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])


@dataclass
class LidarScan:
    """Points in the sensor frame (x forward, y left, z up), their reflectance and object ids."""

    points: np.ndarray
    reflectance: np.ndarray
    ids: np.ndarray


def scan_lidar(scene: SynthScene, T_world_lidar: np.ndarray, azimuth_steps: int, min_range: float, max_range: float) -> LidarScan:
    """One full turn of the spinning LiDAR at `T_world_lidar`; points ordered by azimuth then beam."""
    elevation = np.radians(hdl64_elevations())
    azimuth = np.linspace(np.pi, -np.pi, azimuth_steps, endpoint=False)  # clockwise from behind, as the HDL-64 spins
    az, el = np.meshgrid(azimuth, elevation, indexing="ij")
    local = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3).astype(np.float32)
    directions = rotate(local, T_world_lidar[:3, :3])
    t, ids, normals = scene.cast(T_world_lidar[:3, 3][None], directions)
    keep = np.isfinite(t) & (t >= min_range) & (t <= max_range)
    points = (local[keep] * t[keep, None]).astype(np.float32)
    reflectance = scene.reflectance(ids[keep], normals[keep], directions[keep])
    return LidarScan(points, reflectance, ids[keep])


def drop_depth_edges(depth_m: np.ndarray, jump_m: float) -> np.ndarray:
    """Depth with the far side of every depth jump removed (set to 0), as structured-light and
    time-of-flight sensors lose those pixels: a pixel is dropped when a 3x3 neighbour is nearer by
    more than `jump_m`."""
    valid = depth_m > 0
    nearest = cv2.erode(np.where(valid, depth_m, np.inf).astype(np.float32), np.ones((3, 3), np.uint8))
    out = depth_m.copy()
    out[valid & (depth_m - nearest > jump_m)] = 0
    return out


def encode_depth(depth_m: np.ndarray, scale: float, max_m: float, invalid: int = 0) -> np.ndarray:
    """uint16 depth image: round(metres * scale); missing or beyond `max_m` -> `invalid`."""
    ok = (depth_m > 0) & (depth_m <= max_m) & (np.round(depth_m * scale) < 65535)
    out = np.full(depth_m.shape, invalid, np.uint16)
    out[ok] = np.round(depth_m[ok] * scale).astype(np.uint16)
    return out

