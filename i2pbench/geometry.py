"""Camera geometry: SE(3) helpers, projection, back-projection, z-buffered visibility, pose
perturbation and image resize/crop/pad with the matching intrinsics update.

Pixel convention: u = column, v = row, integer coordinates at pixel centres, origin at the
centre of the top-left pixel. Poses map cloud points into the camera: X_cam = R X + t.
"""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
from scipy.spatial.transform import Rotation


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 from a 3x3 rotation and a translation."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.asarray(t).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    R, t = T[:3, :3], T[:3, 3]
    return make_pose(R.T, -R.T @ t)


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to Nx3 points (result in the points' float dtype)."""
    points = np.asarray(points)
    R, t = T[:3, :3], T[:3, 3]
    out = np.empty_like(points)
    for k in range(3):  # explicit rows: faster than a BLAS call on N x 3 and free of its threading
        out[:, k] = R[k, 0] * points[:, 0] + R[k, 1] * points[:, 1] + R[k, 2] * points[:, 2] + t[k]
    return out


def is_near_identity(T: np.ndarray, rotation_deg: float = 1.0, translation: float = 0.01) -> bool:
    """True when a pose is within `rotation_deg` degrees and `translation` (its units) of the identity."""
    T = np.asarray(T, float)
    angle = np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return bool(angle < rotation_deg and np.linalg.norm(T[:3, 3]) < translation)


def is_rigid(T: np.ndarray, tol: float = 1e-4) -> bool:
    """True for a finite 4x4 with an orthonormal, right-handed rotation and a [0 0 0 1] last row."""
    T = np.asarray(T, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    R = T[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1) < tol
        and np.allclose(T[3], [0, 0, 0, 1], atol=tol)
    )


def rotation_angle_deg(R: np.ndarray) -> float:
    """Geodesic angle of a rotation matrix in degrees."""
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N,2: u, v) and depths z of camera-frame points (z <= 0 gives inf pixels)."""
    x, y, z = (points_cam[:, k].astype(np.float64) for k in range(3))
    uv = np.empty((len(points_cam), 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        uv[:, 0] = (K[0, 0] * x + K[0, 1] * y) / z + K[0, 2]
        uv[:, 1] = K[1, 1] * y / z + K[1, 2]
    uv[z <= 0] = np.inf
    return uv, z


def pixel_index(uv: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rounded integer columns and rows of pixel coordinates, and which of them fall inside the image."""
    finite = np.isfinite(uv).all(axis=1)
    col = np.full(len(uv), -1, np.int64)
    row = np.full(len(uv), -1, np.int64)
    col[finite] = np.floor(uv[finite, 0] + 0.5)
    row[finite] = np.floor(uv[finite, 1] + 0.5)
    inside = finite & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    return col, row, inside


def backproject(depth_m: np.ndarray, K: np.ndarray, max_depth: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (N,3 float32) of valid depth pixels, and their (N,2) pixel (u, v) coordinates."""
    valid = (depth_m > 0) & np.isfinite(depth_m) & (depth_m < max_depth)
    rows, cols = np.nonzero(valid)
    z = depth_m[rows, cols].astype(np.float64)
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    points = np.stack([x, y, z], axis=1).astype(np.float32)
    return points, np.stack([cols, rows], axis=1).astype(np.float32)


def lookup_depth(depth_m: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Depth at the nearest pixel of each (u, v); 0 outside the image."""
    h, w = depth_m.shape
    col, row, inside = pixel_index(uv, w, h)
    out = np.zeros(len(uv), np.float32)
    out[inside] = depth_m[row[inside], col[inside]]
    return out


def nearest_per_pixel(flat: np.ndarray, depth: np.ndarray, size: int) -> np.ndarray:
    """Flat float32 buffer of `size` pixels holding the smallest `depth` that lands on each flat pixel
    index (inf where none lands)."""
    buf = np.full(size, np.inf, np.float32)
    np.minimum.at(buf, flat, np.asarray(depth, np.float32))  # an unbuffered scatter-min (fast since numpy 1.25)
    return buf


def zbuffer(points_cam: np.ndarray, K: np.ndarray, width: int, height: int, splat_radius: int = 0) -> np.ndarray:
    """HxW map of the nearest point depth per pixel (inf where empty); each point covers a square of
    half-size `splat_radius` pixels so that sparse clouds give closed surfaces."""
    uv, z = project(points_cam, K)
    col, row, inside = pixel_index(uv, width, height)
    buf = nearest_per_pixel(row[inside] * width + col[inside], z[inside], width * height).reshape(height, width)
    if splat_radius > 0:
        size = 2 * splat_radius + 1
        buf = cv2.erode(buf, np.ones((size, size), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    return buf


def nearest_point_per_pixel(
    points_cam: np.ndarray, K: np.ndarray, width: int, height: int, splat_radius: int = 0, resolution_m: float = 1e-4
) -> tuple[np.ndarray, np.ndarray]:
    """HxW depth (inf where empty) and index (-1 where empty) of the nearest camera-frame point seen at
    each pixel; with `splat_radius`, each point covers a square of that half-size, nearest winning.

    Depths are compared in `resolution_m` steps; within a step the lower point index wins."""
    uv, z = project(points_cam, K)
    col, row, inside = pixel_index(uv, width, height)
    ids = np.flatnonzero(inside & (z > 0))
    depth = np.full((height, width), np.inf, np.float32)
    index = np.full((height, width), -1, np.int64)
    if len(ids) == 0:
        return depth, index
    # One float64 key per point, depth step then point index: the smallest key is the nearest point.
    slots = 2.0 ** np.ceil(np.log2(len(points_cam) + 1))
    key = np.round(z[ids] / resolution_m) * slots + ids
    if key.max() >= 2.0**53:
        raise ValueError(f"depth {z[ids].max():.1f} m at {resolution_m} m steps over {len(points_cam)} points exceeds float64 keys")
    keys = np.full((height, width), np.inf)
    np.minimum.at(keys, (row[ids], col[ids]), key)
    if splat_radius > 0:
        size = 2 * splat_radius + 1
        keys = cv2.erode(keys, np.ones((size, size), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    found = np.isfinite(keys)
    index[found] = np.mod(keys[found], slots).astype(np.int64)
    depth[found] = z[index[found]]
    return depth, index


def visible_points(
    points_cam: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    depth_m: np.ndarray | None = None,
    splat_radius: int = 2,
    rel_tol: float = 0.03,
    abs_tol: float = 0.03,
) -> np.ndarray:
    """Boolean mask of points inside the image, in front of the camera and not hidden.

    A point is hidden when it lies more than `abs_tol + rel_tol * z` behind the surface: the
    image's depth where that pixel has one, else the splatted z-buffer of the points themselves.
    """
    uv, z = project(points_cam, K)
    col, row, inside = pixel_index(uv, width, height)
    front = inside & (z > 0)
    surface = zbuffer(points_cam[front], K, width, height, splat_radius)
    if depth_m is not None:
        measured = depth_m.astype(np.float32)
        surface = np.where(measured > 0, measured, surface)
    visible = np.zeros(len(points_cam), bool)
    idx = np.nonzero(front)[0]
    ref = surface[row[idx], col[idx]]
    visible[idx] = z[idx] <= ref + abs_tol + rel_tol * z[idx]
    return visible


def overlap_ratio(points: np.ndarray, T_cam_from_cloud: np.ndarray, K: np.ndarray, width: int, height: int, depth_m: np.ndarray | None = None) -> float:
    """Fraction of cloud points that are visible in the image under the pose (see `visible_points`)."""
    if len(points) == 0:
        return 0.0
    cam = transform(T_cam_from_cloud, points.astype(np.float64))
    return float(visible_points(cam, K, width, height, depth_m).mean())


def seed_for(sample_id: str, seed: int = 0) -> int:
    """A stable 63-bit seed from a sample id and a global seed (independent of Python's hash salt)."""
    digest = hashlib.sha256(f"{seed}:{sample_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def perturb_pose(T: np.ndarray, rotation_deg: float, translation_m: float, rng: np.random.Generator) -> np.ndarray:
    """T composed on the camera side with a rigid motion of exactly `rotation_deg` about a random axis
    and `translation_m` along a random direction: returns dT @ T."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    R = Rotation.from_rotvec(np.radians(rotation_deg) * axis).as_matrix()
    return make_pose(R, translation_m * direction) @ T


def resize_intrinsics(K: np.ndarray, scale_x: float, scale_y: float) -> np.ndarray:
    """K of an image resized by (scale_x, scale_y), pixel centres kept: u' = (u + 0.5) s - 0.5."""
    K2 = np.array(K, float)
    K2[0, 0] *= scale_x
    K2[0, 1] *= scale_x
    K2[1, 1] *= scale_y
    K2[0, 2] = (K[0, 2] + 0.5) * scale_x - 0.5
    K2[1, 2] = (K[1, 2] + 0.5) * scale_y - 0.5
    return K2


def resize_image(image: np.ndarray, K: np.ndarray, width: int, height: int, nearest: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Image resized to width x height and its updated K (area filter, or nearest for depth/labels)."""
    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image, np.array(K, float)
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
    resized = cv2.resize(image, (width, height), interpolation=interp)
    return resized, resize_intrinsics(K, width / w, height / h)


def crop_pad(image: np.ndarray, K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """Centre-crop or zero-pad an image to width x height; K's principal point shifts to match.

    Returns the image, K and `{"offset_x", "offset_y"}`: the stored pixel (u, v) is the source pixel
    (u + offset_x, v + offset_y) (positive offset = crop, negative = pad).
    """
    h, w = image.shape[:2]
    off_x, off_y = (w - width) // 2, (h - height) // 2
    out = np.zeros((height, width, *image.shape[2:]), image.dtype)
    sx0, sy0 = max(off_x, 0), max(off_y, 0)
    dx0, dy0 = max(-off_x, 0), max(-off_y, 0)
    cw, ch = min(w - sx0, width - dx0), min(h - sy0, height - dy0)
    out[dy0 : dy0 + ch, dx0 : dx0 + cw] = image[sy0 : sy0 + ch, sx0 : sx0 + cw]
    K2 = np.array(K, float)
    K2[0, 2] -= off_x
    K2[1, 2] -= off_y
    return out, K2, {"offset_x": int(off_x), "offset_y": int(off_y), "source_width": int(w), "source_height": int(h)}


def projected_cloud(sample, max_points: int = 50000, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates, depths and point indices of a sample's cloud points visible under its GT pose
    (a seeded subsample of at most `max_points`); for pictures of samples."""
    cam = transform(sample.T_cam_from_cloud, sample.points.astype(np.float64))
    visible = np.nonzero(visible_points(cam, sample.intrinsics, sample.width, sample.height, sample.depth_m))[0]
    if len(visible) > max_points:
        visible = np.sort(np.random.default_rng(seed).choice(visible, max_points, replace=False))
    uv, z = project(cam[visible], sample.intrinsics)
    return uv, z, visible
