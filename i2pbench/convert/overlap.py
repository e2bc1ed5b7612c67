"""The overlap of a sample: the share of its cloud's points visible in the image under the GT pose.

Two things refine `geometry.overlap_ratio`, each recorded in the sample's `source["visibility"]` so that
`i2pbench validate` recomputes exactly what the converter stored (`sample_overlap`):

- `area` [u0, v0, u1, v1]: only columns u0..u1-1 and rows v0..v1-1 of the stored image hold real pixels
  (KITTI's images are zero-padded to 640x480); points landing on the padding are not in view.
- `footprint_m`: for clouds without an image depth (LiDAR), each point hides the points behind it over
  its voxel's footprint in the image, a square of half-size floor(f * footprint_m / (2 z)) pixels,
  instead of a fixed 2-pixel splat, with a depth tolerance of 3 cm + 5 % of the range. A fixed splat lets
  the nearer points of a cloud fused from several scans hide the farther ones of grazing surfaces (the
  road): on synthetic KITTI fused from 11 scans it called 62-71 % of the points visible where the
  renderer's object ids say 85-87 %; the footprint test gives 85-87 % (98.7 % of points classified as
  the ids say).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry import overlap_ratio, pixel_index, project, transform, zbuffer

FOOTPRINT_ABS_TOL = 0.03
FOOTPRINT_REL_TOL = 0.05
MAX_FOOTPRINT_PX = 8


def area_camera(K: np.ndarray, area: tuple[int, int, int, int]) -> tuple[np.ndarray, int, int]:
    """K, width and height of the sub-image `area` [u0, v0, u1, v1] of an image with intrinsics K."""
    u0, v0, u1, v1 = (int(x) for x in area)
    K2 = np.array(K, np.float64)
    K2[0, 2] -= u0
    K2[1, 2] -= v0
    return K2, u1 - u0, v1 - v0


def footprint_visible(points_cam: np.ndarray, K: np.ndarray, width: int, height: int, footprint_m: float) -> np.ndarray:
    """Mask of camera-frame points inside the image, in front of the camera and not hidden by a nearer
    point whose voxel footprint (see the module docstring) covers their pixel."""
    uv, z = project(points_cam, K)
    col, row, inside = pixel_index(uv, width, height)
    front = np.flatnonzero(inside & (z > 0))
    radius = np.minimum(np.floor(K[0, 0] * footprint_m / (2 * z[front])), MAX_FOOTPRINT_PX).astype(int)
    surface = np.full((height, width), np.inf, np.float32)
    for r in np.unique(radius):
        np.minimum(surface, zbuffer(points_cam[front[radius == r]], K, width, height, int(r)), out=surface)
    visible = np.zeros(len(points_cam), bool)
    zf = z[front]
    visible[front] = zf <= surface[row[front], col[front]] + FOOTPRINT_ABS_TOL + FOOTPRINT_REL_TOL * zf
    return visible


def overlap(
    points: np.ndarray,
    T_cam_from_cloud: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    depth_m: np.ndarray | None = None,
    area: tuple[int, int, int, int] | None = None,
    footprint_m: float | None = None,
) -> float:
    """Share of the cloud's points visible in the image (its real `area` only), by `footprint_visible`
    when `footprint_m` is given (clouds without depth), else by `geometry.overlap_ratio`."""
    if len(points) == 0:
        return 0.0
    if area is not None:
        depth_m = None if depth_m is None else depth_m[area[1] : area[3], area[0] : area[2]]
        K, width, height = area_camera(K, area)
    if footprint_m is None:
        return overlap_ratio(points, T_cam_from_cloud, K, width, height, depth_m)
    cam = transform(np.asarray(T_cam_from_cloud, np.float64), np.asarray(points, np.float64))
    return float(footprint_visible(cam, K, width, height, footprint_m).mean())


def visibility_spec(area: tuple[int, int, int, int] | None, footprint_m: float | None) -> dict[str, Any]:
    """The `source["visibility"]` entry describing how a sample's overlap was computed."""
    spec: dict[str, Any] = {}
    if area is not None:
        spec["area"] = [int(x) for x in area]
    if footprint_m is not None:
        spec["footprint_m"] = float(footprint_m)
    return spec


def sample_overlap(sample) -> float:
    """A stored sample's overlap recomputed as its converter computed it (`source["visibility"]`)."""
    spec = sample.source.get("visibility") or {}
    area = spec.get("area")
    return overlap(sample.points, sample.T_cam_from_cloud, sample.intrinsics, sample.width, sample.height, sample.depth_m,
                   None if area is None else tuple(area), spec.get("footprint_m"))


def padded_area(crop: dict[str, int], width: int, height: int) -> tuple[int, int, int, int]:
    """[u0, v0, u1, v1] of the real pixels in an image cropped/padded by `geometry.crop_pad` (`crop` is
    its offsets and source size)."""
    u0, v0 = max(-crop["offset_x"], 0), max(-crop["offset_y"], 0)
    u1 = u0 + min(crop["source_width"] - max(crop["offset_x"], 0), width - u0)
    v1 = v0 + min(crop["source_height"] - max(crop["offset_y"], 0), height - v0)
    return u0, v0, u1, v1
