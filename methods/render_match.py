"""`render-match`: a classical, training-free baseline that renders the cloud at the prior and matches
keypoints between that rendering and the real image.

Per test sample, given the pose prior T:
1. **render**: the coloured cloud is splatted into a virtual image at T with the image's intrinsics
   (z-buffer: the nearest point wins each pixel, every point covers a square of half-size
   `splat_radius`); an index buffer keeps, per pixel, which cloud point painted it. Holes up to
   `hole_fill_px` wide inside the rendered surface are painted with the mean colour around them, for
   the appearance only (no point is lifted from a hole).
2. **features**: keypoints and descriptors on the real and the rendered image (OpenCV SIFT, or ORB:
   `features`); on the rendering only keypoints at least `rim_px` and `rim_clearance` keypoint sizes
   inside the painted area (a descriptor overlapping the unpainted rim describes the rendering's edge,
   not the scene).
3. **match**: nearest neighbours with Lowe's ratio test (`ratio`) and, with `mutual`, a cross check.
4. **lift**: each matched rendered keypoint becomes the cloud point behind its pixel (index buffer).
   Keypoints on empty or hole pixels and at depth discontinuities (depth range in a
   `edge_window_px` window above `edge_abs_m + edge_rel * z`) are dropped. The pair is (real keypoint,
   that cloud point); score: 1 - best / second-best descriptor distance. (Moving the real keypoint by
   the offset between the rendered keypoint and that point's own projection was tried: it made the
   poses worse on the demo data, so it is not done.)
With `iterations` > 1 the pose is estimated from these correspondences (the shared `estimate_pose`)
and the cloud is rendered again at that pose; the last round's correspondences are returned and the
runner estimates the final pose.

Honesty: the method reads only the image, intrinsics, cloud and colours of the `SampleView` and the
prior. It does NOT use the image's depth map, which real I2P inputs (an RGB image and a point cloud)
do not have, nor the segments.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from i2pbench.errors import ConfigError
from i2pbench.geometry import nearest_point_per_pixel, pixel_index, seed_for, transform
from i2pbench.method import Method, Prediction, SampleView
from i2pbench.pose import estimate_pose

MIN_POSE_INLIERS = 12  # an intermediate pose with fewer PnP inliers is not trusted for re-rendering


@dataclass(frozen=True)
class RenderMatchConfig:
    features: Literal["auto", "sift", "orb"] = "auto"  # auto: SIFT when OpenCV has it, else ORB
    max_features: int = 2000  # per image
    ratio: float = 0.8  # Lowe's ratio test: best distance < ratio * second best
    mutual: bool = True  # keep a match only when it is also the best match the other way
    splat_radius: int = 2  # px: half-size of the square each point covers in the rendering
    hole_fill_px: int = 2  # px: holes up to about twice this wide inside the rendering are filled
    rim_px: float = 4.0  # rendered keypoints at least this far inside the painted area,
    rim_clearance: float = 1.0  # and at least this many keypoint sizes
    edge_window_px: int = 2  # px: half-size of the window of the depth-discontinuity test
    edge_abs_m: float = 0.05
    edge_rel: float = 0.03
    iterations: int = 2  # render-match rounds; >1 re-renders at the pose estimated from the last round
    pnp_setting: Literal["reference", "fast"] = "reference"  # the estimate_pose setting between rounds
    seed: int = 0  # RANSAC seed between rounds (combined with the sample id)

    def __post_init__(self) -> None:
        if self.max_features < 8 or not 0 < self.ratio <= 1:
            raise ValueError("max_features must be >= 8 and ratio in (0, 1]")
        if min(self.splat_radius, self.hole_fill_px, self.edge_window_px) < 0:
            raise ValueError("splat_radius, hole_fill_px and edge_window_px must be >= 0")
        if min(self.rim_px, self.rim_clearance, self.edge_abs_m, self.edge_rel) < 0 or self.iterations < 1:
            raise ValueError("rim_px, rim_clearance, edge_abs_m and edge_rel must be >= 0 and iterations >= 1")


@dataclass
class Rendering:
    """A splatted view of the cloud: colour, depth (inf = empty) and point index (-1 = empty) per pixel.

    `index` and `depth` are the splatted buffers before hole filling; `image` and `painted` (the pixels
    with colour) include the filled holes."""

    image: np.ndarray  # HxWx3 uint8
    depth: np.ndarray  # HxW float32
    index: np.ndarray  # HxW int64
    painted: np.ndarray  # HxW bool


def render_cloud(points_cam: np.ndarray, colors: np.ndarray, K: np.ndarray, width: int, height: int, splat_radius: int, hole_fill_px: int) -> Rendering:
    """Z-buffered square splats of camera-frame points, with the index of the point behind each pixel."""
    depth, index = nearest_point_per_pixel(points_cam, K, width, height, splat_radius)
    covered = index >= 0
    image = np.zeros((height, width, 3), np.uint8)
    image[covered] = colors[index[covered]]
    painted = covered
    if hole_fill_px > 0:
        size = 2 * hole_fill_px + 1
        painted = cv2.morphologyEx(covered.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((size, size), np.uint8)).astype(bool) | covered
        holes = painted & ~covered
        if holes.any():  # each hole pixel: the mean colour of the painted pixels around it
            box = (2 * hole_fill_px + 3,) * 2
            total = cv2.boxFilter(image.astype(np.float32), -1, box, normalize=False)
            count = cv2.boxFilter(covered.astype(np.float32), -1, box, normalize=False)
            image[holes] = np.round(total[holes] / np.maximum(count[holes], 1)[:, None]).astype(np.uint8)
    return Rendering(image, depth, index, painted)


def _detector(kind: str, max_features: int) -> tuple[Any, int]:
    """An OpenCV feature detector-descriptor and the norm its descriptors are matched with."""
    if kind == "sift":
        return cv2.SIFT_create(nfeatures=max_features), cv2.NORM_L2
    return cv2.ORB_create(nfeatures=max_features), cv2.NORM_HAMMING


def resolve_features(kind: str) -> str:
    """The detector `kind` names ('auto' = SIFT when this OpenCV build has it, else ORB)."""
    has_sift = hasattr(cv2, "SIFT_create")
    if kind == "sift" and not has_sift:
        raise ConfigError(f"OpenCV {cv2.__version__} has no SIFT; use features = 'orb' or 'auto'")
    return kind if kind != "auto" else ("sift" if has_sift else "orb")


def detect(detector: Any, image: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Keypoint positions (N,2 float64, u, v), sizes (N,, px) and descriptors (or None) of an RGB image."""
    gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    keypoints, descriptors = detector.detectAndCompute(gray, None if mask is None else mask.astype(np.uint8))
    uv = np.array([kp.pt for kp in keypoints], np.float64).reshape(-1, 2)
    return uv, np.array([kp.size for kp in keypoints], np.float64), descriptors


def match_descriptors(a: np.ndarray | None, b: np.ndarray | None, norm: int, ratio: float, mutual: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index pairs (ia, ib) passing Lowe's ratio test (and the mutual check) and their scores
    1 - best / second-best distance."""
    empty = np.zeros(0, np.int64)
    if a is None or b is None or len(a) < 2 or len(b) < 2:
        return empty, empty, np.zeros(0, np.float32)
    matcher = cv2.BFMatcher(norm)
    pairs = [m for m in matcher.knnMatch(a, b, k=2) if len(m) == 2]
    ia = np.array([m[0].queryIdx for m in pairs], np.int64)
    ib = np.array([m[0].trainIdx for m in pairs], np.int64)
    d1 = np.array([m[0].distance for m in pairs], np.float64)
    d2 = np.array([m[1].distance for m in pairs], np.float64)
    keep = d1 < ratio * d2
    if mutual and keep.any():
        back = np.array([m.trainIdx for m in matcher.match(b, a)], np.int64)  # best a for every b
        keep &= back[ib] == ia
    with np.errstate(divide="ignore", invalid="ignore"):
        scores = np.where(d2 > 0, 1.0 - d1 / d2, 0.0)
    return ia[keep], ib[keep], scores[keep].astype(np.float32)


def liftable(rendering: Rendering, window: int, abs_m: float, rel: float) -> np.ndarray:
    """HxW bool: pixels painted by a point (not empty, not a filled hole) and away from depth
    discontinuities (depth range of the painted pixels in the window <= abs_m + rel * depth)."""
    size = 2 * window + 1
    kernel = np.ones((size, size), np.uint8)
    covered = rendering.index >= 0
    nearest = cv2.erode(rendering.depth, kernel, borderType=cv2.BORDER_REPLICATE)
    farthest = cv2.dilate(np.where(covered, rendering.depth, 0).astype(np.float32), kernel, borderType=cv2.BORDER_REPLICATE)
    with np.errstate(invalid="ignore"):
        smooth = farthest - nearest <= abs_m + rel * rendering.depth
    return covered & smooth


class RenderMatch(Method):
    """Render the cloud at the prior, match SIFT/ORB keypoints to the image, lift them to cloud points."""

    name = "render-match"
    Config = RenderMatchConfig

    def __init__(self, config: RenderMatchConfig | None = None, device: str = "cpu"):
        super().__init__(config, device)
        self.features = resolve_features(self.config.features)

    def fingerprint(self) -> dict[str, Any]:
        return {"features": self.features, "opencv": cv2.__version__}

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        cfg: RenderMatchConfig = self.config
        timings = {"render": 0.0, "features": 0.0, "match": 0.0}
        detector, norm = _detector(self.features, cfg.max_features)
        start = time.perf_counter()
        real_uv, _, real_desc = detect(detector, view.image)
        timings["features"] += time.perf_counter() - start
        cloud = view.points.astype(np.float64)
        pose = np.array(prior, np.float64)
        for round_ in range(cfg.iterations):
            pixels, points, scores = self._match_at(view, cloud, pose, detector, norm, real_uv, real_desc, timings)
            if round_ == cfg.iterations - 1:
                break
            start = time.perf_counter()
            result = estimate_pose(pixels, points, view.intrinsics, cfg.pnp_setting, seed_for(view.sample_id, cfg.seed))
            timings["iterate_pose"] = timings.get("iterate_pose", 0.0) + time.perf_counter() - start
            if not result.success or result.n_inliers < MIN_POSE_INLIERS:
                break  # keep this round's correspondences: re-rendering at an untrusted pose helps nobody
            pose = result.T
        return Prediction(view.sample_id, pixels, points, scores, timings=timings)

    def _match_at(self, view: SampleView, cloud: np.ndarray, pose: np.ndarray, detector: Any, norm: int, real_uv: np.ndarray, real_desc: np.ndarray | None, timings: dict[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Correspondences (real pixels, cloud points, scores) from one rendering at `pose`."""
        cfg: RenderMatchConfig = self.config
        K, width, height = view.intrinsics, view.width, view.height
        start = time.perf_counter()
        cam = transform(pose, cloud)
        rendering = render_cloud(cam, view.colors, K, width, height, cfg.splat_radius, cfg.hole_fill_px)
        lift_ok = liftable(rendering, cfg.edge_window_px, cfg.edge_abs_m, cfg.edge_rel)
        timings["render"] += time.perf_counter() - start

        start = time.perf_counter()
        painted = rendering.painted.astype(np.uint8)
        rend_uv, size, rend_desc = detect(detector, rendering.image, painted)
        col, row, clear = pixel_index(rend_uv, width, height)
        rim_distance = cv2.distanceTransform(painted, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        clear[clear] = rim_distance[row[clear], col[clear]] >= np.maximum(cfg.rim_px, cfg.rim_clearance * size[clear])
        rend_uv, rend_desc = rend_uv[clear], None if rend_desc is None else rend_desc[clear]
        timings["features"] += time.perf_counter() - start

        start = time.perf_counter()
        i_real, i_rend, scores = match_descriptors(real_desc, rend_desc, norm, cfg.ratio, cfg.mutual)
        col, row, inside = pixel_index(rend_uv[i_rend], width, height)
        ok = inside.copy()
        ok[inside] = lift_ok[row[inside], col[inside]]
        i_real, i_rend, scores = i_real[ok], i_rend[ok], scores[ok]
        ids = rendering.index[row[ok], col[ok]]
        timings["match"] += time.perf_counter() - start
        return real_uv[i_real].astype(np.float32), view.points[ids].astype(np.float32), scores
