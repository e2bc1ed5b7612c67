"""Pictures of single samples: methods' correspondences side by side (`compare_<sample>.png`) and the
sample's segmentation (`segments_<sample>.png`).

A comparison column per method row: the image on top, beneath it the cloud drawn from a viewpoint
swung aside and above the camera (`offset_view`), so a correspondence line runs from the pixel to where
its cloud point lies in 3D and inliers (green) and outliers (red, by the run's IR rule) show the geometry.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from i2pbench.errors import RunFormatError
from i2pbench.geometry import make_pose, nearest_point_per_pixel, project, projected_cloud, transform
from i2pbench.sample import Sample

from .plotting import label_of, pyplot, save, suptitle
from .run_data import RunData, load_correspondences


def file_stem(sample_id: str) -> str:
    """A sample id as part of a file name (`7scenes/fire/seq-01/0` -> `7scenes__fire__seq-01__0`)."""
    return sample_id.replace("/", "__")


def load_sample(run: RunData, sample_id: str) -> Sample:
    """A test sample of the run, read from the data root config.json records."""
    from i2pbench.reader import SampleReader

    if run.data_root is None:
        raise RunFormatError(f"{run.root}/config.json: no data root recorded, cannot load {sample_id}")
    where = run.results.loc[run.results["sample_id"] == sample_id, ["dataset", "scene"]].iloc[0]
    return SampleReader(run.data_root, datasets=[where["dataset"]], scenes=[where["scene"]], sample_ids=[sample_id]).get(sample_id)


def _rotation(axis: int, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def offset_view(sample: Sample, yaw_deg: float = 30.0, pitch_deg: float = 20.0, pull_back: float = 0.3) -> np.ndarray:
    """T_view_from_cloud of a virtual camera looking at the point the GT camera looks at (on its axis at
    the median depth d of the visible cloud) from `yaw_deg` to the side and `pitch_deg` above, at
    (1 + `pull_back`) d from it."""
    _, z, _ = projected_cloud(sample, 20000)
    d = float(np.median(z)) if len(z) else 1.0
    R = _rotation(1, yaw_deg) @ _rotation(0, -pitch_deg)  # the view's axes in GT-camera coordinates
    centre = np.array([0.0, 0.0, d]) - R[:, 2] * d * (1 + pull_back)
    return make_pose(R.T, -R.T @ centre) @ sample.T_cam_from_cloud


def render_view(sample: Sample, T_view: np.ndarray, splat_radius: int = 2) -> np.ndarray:
    """An image-sized RGB picture of the cloud in its own colours seen through the sample's intrinsics
    from `T_view` (nearest point per pixel, splatted; white where empty)."""
    cam = transform(T_view, sample.points.astype(np.float64))
    _, index = nearest_point_per_pixel(cam, sample.intrinsics, sample.width, sample.height, splat_radius)
    canvas = np.full((sample.height, sample.width, 3), 255, np.uint8)
    canvas[index >= 0] = sample.colors[index[index >= 0]]
    return canvas


def classify_correspondences(run: RunData, sample: Sample, pixels: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """(scored, inlier, rule) per correspondence, by the run's IR definition: the 3D radius from the
    image's own depth (pixels without depth are not scored), or, for a sample without depth, the pixel
    radius of IR_px on the GT reprojection."""
    from i2pbench.metrics import inlier_mask_3d, metric_scale, reprojection_errors

    evaluation = run.evaluation()
    if sample.depth is None:
        radius_px = float(evaluation["ir_px_radius"])
        inlier = reprojection_errors(pixels, points, sample.intrinsics, sample.T_cam_from_cloud) < radius_px
        return np.ones(len(pixels), bool), inlier, f"IR_px, {radius_px:g} px"
    radius = float(evaluation["ir_radius_m"])
    scored, inlier = inlier_mask_3d(pixels, points, sample.depth_m, sample.intrinsics, sample.T_cam_from_cloud, radius, metric_scale(sample))
    return scored, inlier, f"IR, 3D radius {radius * 100:g} cm"


def _panel(ax, run: RunData, sample: Sample, picture: np.ndarray, T_view: np.ndarray, method: str, cell: str, max_lines: int, seed: int) -> str:
    """One method's column: the stacked picture with its correspondence lines; returns the IR rule."""
    ax.imshow(picture)
    ax.axis("off")
    result = run.main[(run.main["method"] == method) & (run.main["sample_id"] == sample.sample_id) & (run.main["cell"] == cell)]
    status = str(result["status"].iloc[0]) if len(result) else "not run"
    scores = f"RMSE {result['RMSE'].iloc[0]:.3f} m" if len(result) and np.isfinite(result["RMSE"].iloc[0]) else f"no pose ({status})"
    corr = load_correspondences(run, method, sample.sample_id, cell)
    if corr is None:
        ax.set_title(f"{label_of(run, method)}\nno correspondences; {scores}", fontsize=9)
        return ""
    pixels, points = corr["pixels"].reshape(-1, 2).astype(np.float64), corr["points"].reshape(-1, 3).astype(np.float64)
    scored, inlier, rule = classify_correspondences(run, sample, pixels, points)
    uv, z = project(transform(T_view, points), sample.intrinsics)
    inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < sample.width) & (uv[:, 1] >= 0) & (uv[:, 1] < sample.height)
    shown = np.nonzero(scored & inside)[0]
    if len(shown) > max_lines:
        shown = np.sort(np.random.default_rng(seed).choice(shown, max_lines, replace=False))
    for k in shown:
        ax.plot([pixels[k, 0], uv[k, 0]], [pixels[k, 1], uv[k, 1] + sample.height], color="limegreen" if inlier[k] else "red", linewidth=0.6, alpha=0.8)
    n_scored = int(scored.sum())
    ir = inlier.sum() / n_scored if n_scored else float("nan")
    ax.set_title(f"{label_of(run, method)}\n{len(pixels)} corr., inlier share {ir:.3f}, {scores}\n{len(shown)} drawn", fontsize=9)
    return rule


def compare_figure(run: RunData, cell: str, sample_id: str, methods: list[str], why: str, out: Path, max_lines: int = 80, seed: int = 0) -> Path:
    """`compare_<sample>.png`: a column per method row on one sample (see the module docstring); at most
    `max_lines` lines per method, a seeded choice, green inliers, red outliers."""
    sample = load_sample(run, sample_id)
    T_view = offset_view(sample)
    picture = np.concatenate([sample.image, render_view(sample, T_view)], axis=0)
    plt = pyplot()
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 7.2), squeeze=False, layout="constrained")
    rules = set()
    for ax, method in zip(axes[0], methods):
        rules.add(_panel(ax, run, sample, picture, T_view, method, cell, max_lines, seed))
    rules.discard("")
    rule = f"; green inlier, red outlier ({', '.join(sorted(rules))})" if rules else ""
    suptitle(fig, run, f"{sample_id} (cell {cell}): {why}\ntop: the image; bottom: the cloud seen 30° aside and 20° above the camera{rule}")
    return save(fig, out / f"compare_{file_stem(sample_id)}.png")


def segments_figure(run: RunData, sample_id: str, out: Path) -> Path | None:
    """`segments_<sample>.png`: the 2D segments over the image, the 3D segments projected by the GT pose
    (coloured as their best-matching 2D segment, grey without one) and the GT edges between them
    (`i2pbench.segment.visualize`); None when the sample has no segments."""
    from i2pbench.segment.visualize import draw_graph, overlay_segments

    sample = load_sample(run, sample_id)
    if sample.seg2d is None or sample.seg3d is None:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), layout="constrained")
    axes[0].imshow(overlay_segments(sample.image, sample.seg2d))
    axes[0].set_title(f"2D segments ({int(sample.seg2d.max())})", fontsize=9)
    draw_graph(axes[1], sample, draw_edges=False)
    axes[1].set_title(f"3D segments ({int(sample.seg3d.max()) + 1}) projected by the GT pose,\ncoloured as their best-matching 2D segment (grey: none)", fontsize=9)
    draw_graph(axes[2], sample)
    for ax in axes:
        ax.axis("off")
    records = run.segmentation().get(sample.dataset) or [None]
    used = ", ".join(r["segmenter"] if r else "none" for r in records)
    suptitle(fig, run, f"{sample_id}: segments by {used}; right: GT heterogeneous edges (lines from 3D to 2D segment centres, width by IoU)")
    return save(fig, out / f"segments_{file_stem(sample_id)}.png")
