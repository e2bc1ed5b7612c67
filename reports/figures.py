"""Report figures (PNG, matplotlib Agg): RR against the RMSE threshold, RR against the prior noise, and
correspondence pictures (the image beside the projected cloud, green inlier / red outlier lines)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pandas as pd

from i2pbench.errors import RunFormatError

from .run_data import PRIOR_COLUMNS, RunData, load_correspondences, pictured_samples


MARKERS = "osD^v<>p"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(run: RunData, method: str) -> str:
    return method + (" †" if method in run.oracle_methods else "")


def recall_at(frame: pd.DataFrame, thresholds: np.ndarray) -> np.ndarray:
    """RR at each RMSE threshold: per scene the share of samples with RMSE < threshold (a failed
    registration, RMSE NaN, never counts), then the mean over scenes."""
    rmse = frame["RMSE"].to_numpy(float)
    hits = np.where(np.isnan(rmse)[:, None], False, rmse[:, None] < thresholds[None, :])
    scene = (frame["dataset"] + "/" + frame["scene"]).to_numpy()
    per_scene = [hits[scene == s].mean(axis=0) for s in pd.unique(scene)]
    return np.mean(per_scene, axis=0)


def rr_vs_threshold(run: RunData, out: Path) -> Path:
    """One panel per cell: RR against the RMSE threshold (0 to 4x the run's threshold, or further to the
    90th percentile of the RMSEs), a curve per method, the run's threshold dotted."""
    plt = _pyplot()
    cells = list(pd.unique(run.main["cell"]))
    fig, axes = plt.subplots(1, len(cells), figsize=(5.2 * len(cells), 4), squeeze=False)
    for ax, cell in zip(axes[0], cells):
        frame = run.main[run.main["cell"] == cell]
        thresholds = run.rr_thresholds(cell)
        finite = frame["RMSE"][np.isfinite(frame["RMSE"])]
        top = max(4 * max(thresholds, default=0.0), float(finite.quantile(0.9)) if len(finite) else 0.0, 0.05)
        grid = np.linspace(0.0, top, 200)
        for method in run.methods:
            part = frame[frame["method"] == method]
            if len(part):
                ax.plot(grid * 100, recall_at(part, grid), label=_label(run, method), linestyle="--" if method in run.oracle_methods else "-")
        for threshold in thresholds:
            ax.axvline(threshold * 100, color="gray", linestyle=":", label=f"run's RR threshold {threshold * 100:g} cm")
        ax.set(xlabel="RMSE threshold (cm)", ylabel="RR", ylim=(-0.02, 1.02), title=f"cell {cell}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    _suptitle(fig, run, "Registration recall against the RMSE threshold")
    return _save(fig, out / "rr_vs_rmse_threshold.png")


def rr_vs_prior_noise(run: RunData, out: Path) -> Path:
    """RR (at the run's threshold) against the pose-prior noise, one line per method (and cell, when the
    run has several); with one noise level only, one point per line and a title saying so."""
    plt = _pyplot()
    results = run.results
    fig, ax = plt.subplots(figsize=(6, 4))
    levels = list(results[list(PRIOR_COLUMNS)].drop_duplicates().sort_values(list(PRIOR_COLUMNS)).itertuples(index=False))
    cells = list(pd.unique(results["cell"]))
    lines = [(method, cell) for method in run.methods for cell in cells]
    for k, (method, cell) in enumerate(lines):
        part = results[(results["method"] == method) & (results["cell"] == cell)]
        xs, ys = [], []
        for x, (rot, trans) in enumerate(levels):
            level = part[(part["prior_rotation_deg"] == rot) & (part["prior_translation_m"] == trans)]
            if len(level):
                xs.append(x)
                ys.append(_recall(level))
        label = _label(run, method) + (f" [{cell}]" if len(cells) > 1 else "")
        # distinct, shrinking markers keep coinciding points (e.g. everyone at RR = 1) visible
        ax.plot(xs, ys, marker=MARKERS[k % len(MARKERS)], markersize=9 - 5 * k / max(len(lines), 1), label=label, linestyle="--" if method in run.oracle_methods else "-")
    main = set(results.loc[results["prior_level"] == "main", list(PRIOR_COLUMNS)].itertuples(index=False, name=None))
    ax.set_xticks(range(len(levels)), [f"{r:g}°\n{t * 100:g} cm" + ("\n(tables)" if (r, t) in main else "") for r, t in levels])
    ax.set(xlabel="pose-prior noise (rotation, translation)", ylabel="RR", ylim=(-0.02, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    note = "" if len(levels) > 1 else " (only one noise level in this run)"
    _suptitle(fig, run, "Registration recall against the pose-prior noise" + note)
    return _save(fig, out / "rr_vs_prior_noise.png")


def _recall(frame: pd.DataFrame) -> float:
    """RR as the run scored it (per-sample RR flags), per scene then over scenes."""
    return float(frame.groupby(["dataset", "scene"])["RR"].mean().mean())


def projected_cloud_panel(sample, max_points: int = 200000, fill_px: float = 2.0) -> np.ndarray:
    """An image-sized RGB picture of the cloud's visible points in their own colours, seen from the GT
    pose; empty pixels within `fill_px` of a point take the nearest point's colour (background white)."""
    from scipy.ndimage import distance_transform_edt

    from i2pbench.geometry import pixel_index
    from i2pbench.geometry import projected_cloud

    uv, _, index = projected_cloud(sample, max_points)
    col, row, inside = pixel_index(uv, sample.width, sample.height)
    canvas = np.full_like(sample.image, 255)
    canvas[row[inside], col[inside]] = sample.colors[index[inside]]
    painted = np.zeros(sample.image.shape[:2], bool)
    painted[row[inside], col[inside]] = True
    if painted.any():
        distance, (near_r, near_c) = distance_transform_edt(~painted, return_indices=True)
        fill = ~painted & (distance <= fill_px)
        canvas[fill] = canvas[near_r[fill], near_c[fill]]
    return canvas


def classify_correspondences(run: RunData, sample, pixels: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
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


def correspondence_figure(run: RunData, method: str, sample_id: str, out: Path, max_lines: int = 150, seed: int = 0) -> Path:
    """The image (left) beside the cloud projected by the GT pose (right), with a line from each
    predicted pixel to its cloud point's GT projection: green inliers, red outliers (the run's IR rule,
    `classify_correspondences`); at most `max_lines` lines, a seeded choice."""
    from i2pbench.geometry import project, transform
    from i2pbench.reader import SampleReader

    corr = load_correspondences(run, method, sample_id)
    if corr is None:
        raise RunFormatError(f"{run.root}: no predictions stored for {method} on {sample_id}")
    if run.data_root is None:
        raise RunFormatError(f"{run.root}/config.json: no data root recorded, cannot load {sample_id}")
    where = run.results.loc[run.results["sample_id"] == sample_id, ["dataset", "scene"]].iloc[0]
    sample = SampleReader(run.data_root, datasets=[where["dataset"]], scenes=[where["scene"]], sample_ids=[sample_id]).get(sample_id)
    pixels, points = corr["pixels"].reshape(-1, 2), corr["points"].reshape(-1, 3)
    scored, inlier, rule = classify_correspondences(run, sample, pixels, points)
    uv, z = project(transform(sample.T_cam_from_cloud, points.astype(np.float64)), sample.intrinsics)
    shown = np.nonzero(scored & np.isfinite(uv).all(axis=1) & (z > 0))[0]
    if len(shown) > max_lines:
        shown = np.sort(np.random.default_rng(seed).choice(shown, max_lines, replace=False))
    plt = _pyplot()
    w = sample.width
    fig, ax = plt.subplots(figsize=(12, 4.8))
    ax.imshow(np.concatenate([sample.image, projected_cloud_panel(sample)], axis=1))
    for k in shown:
        ax.plot([pixels[k, 0], uv[k, 0] + w], [pixels[k, 1], uv[k, 1]], color="limegreen" if inlier[k] else "red", linewidth=0.7, alpha=0.8)
    n_scored = int(scored.sum())
    ir = inlier.sum() / n_scored if n_scored else float("nan")
    cell = f" (cell {corr['cell']})" if "cell" in corr else ""
    ax.set_title(
        f"{_label(run, method)}{cell} on {sample_id}: {len(pixels)} correspondences, inlier ratio {ir:.3f} "
        f"({rule}); {len(shown)} drawn, green inlier, red outlier",
        fontsize=9,
    )
    ax.set_xlim(-0.5, 2 * w - 0.5)
    ax.set_ylim(sample.height - 0.5, -0.5)
    ax.axis("off")
    _suptitle(fig, run, "")
    return _save(fig, out / f"correspondences_{method}_{sample_id.replace('/', '__')}.png")


def all_figures(run: RunData, out: Path) -> list[Path]:
    """Every figure the run supports: the two RR curves, and a correspondence picture per stored sample."""
    paths = [rr_vs_threshold(run, out), rr_vs_prior_noise(run, out)]
    for method, sample_id in pictured_samples(run):
        paths.append(correspondence_figure(run, method, sample_id, out))
    return paths


def _suptitle(fig, run: RunData, title: str) -> None:
    """The figure's title, with the run's leak warnings wrapped beneath it in red."""
    width = int(fig.get_figwidth() * 14)
    warning = "\n".join(textwrap.fill(w, width) for w in run.leak_warnings)
    if warning:
        title = f"{title}\n{warning}" if title else warning
    if title:
        fig.suptitle(title, fontsize=8 if warning else 10, color="red" if warning else "black")


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path
