"""Report figures (PNG, matplotlib Agg): RR against its threshold, RR against the prior noise, and per
chosen sample the methods' correspondences side by side and its segmentation (`pictures`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from i2pbench.evaluate import EvalConfig

from .pictures import compare_figure, segments_figure
from .plotting import label_of, legend_below, pyplot, save, suptitle
from .run_data import PRIOR_COLUMNS, RunData, compared_methods, compared_samples

MARKERS = "osD^v<>p"


def recall_at(frame: pd.DataFrame, thresholds: np.ndarray, config: EvalConfig = EvalConfig()) -> np.ndarray:
    """RR at each threshold by the run's RR rule: RMSE < threshold, or (rule `rte_rre`) RTE < threshold
    and RRE (the definition in force) < `rr_rre_deg`; a failed registration (no pose) never counts. Then
    per scene the share of samples, and the mean over scenes (or over all samples, averaging `pairs`)."""
    if config.rr_definition == "rte_rre":
        value = frame["RTE"].to_numpy(float)
        value = np.where(frame[config.rre_column].to_numpy(float) < config.rr_rre_deg, value, np.nan)
    else:
        value = frame["RMSE"].to_numpy(float)
    hits = np.where(np.isnan(value)[:, None], False, value[:, None] < thresholds[None, :])
    if config.averaging == "pairs":
        return hits.mean(axis=0)
    scene = (frame["dataset"] + "/" + frame["scene"]).to_numpy()
    return np.mean([hits[scene == s].mean(axis=0) for s in pd.unique(scene)], axis=0)


def rr_vs_threshold(run: RunData, out: Path) -> Path:
    """One panel per cell: RR against the threshold of the run's RR rule (the RMSE, or the RTE beside a
    fixed RRE threshold), 0 to 4x the run's threshold or further to the 90th percentile of the values,
    a curve per method, the run's thresholds dotted; at those thresholds the curves equal the tables' RR."""
    plt = pyplot()
    config = run.eval_config()
    quantity = "RTE" if config.rr_definition == "rte_rre" else "RMSE"
    scale, unit = (1.0, "m") if quantity == "RTE" else (100.0, "cm")
    cells = list(pd.unique(run.main["cell"]))
    fig, axes = plt.subplots(1, len(cells), figsize=(5.2 * len(cells), 4), squeeze=False, layout="constrained")
    for ax, cell in zip(axes[0], cells):
        frame = run.main[run.main["cell"] == cell]
        thresholds = run.rr_thresholds(cell)
        finite = frame[quantity][np.isfinite(frame[quantity])]
        top = max(4 * max(thresholds, default=0.0), float(finite.quantile(0.9)) if len(finite) else 0.0, 0.05)
        grid = np.linspace(0.0, top, 200)
        for method in run.methods:
            part = frame[frame["method"] == method]
            if len(part):
                ax.plot(grid * scale, recall_at(part, grid, config), label=label_of(run, method), linestyle="--" if method in run.oracle_methods else "-")
        for threshold in thresholds:
            ax.axvline(threshold * scale, color="gray", linestyle=":", label=f"run's RR threshold {threshold * scale:g} {unit}")
        ax.set(xlabel=f"{quantity} threshold ({unit})", ylabel="RR", ylim=(-0.02, 1.02), title=f"cell {cell}")
        ax.grid(alpha=0.3)
    legend_below(fig, axes[0])
    rule = f" (and RRE < {config.rr_rre_deg:g}°, the run's rule)" if quantity == "RTE" else ""
    suptitle(fig, run, f"Registration recall against the {quantity} threshold{rule}")
    return save(fig, out / "rr_vs_rmse_threshold.png")


def rr_vs_prior_noise(run: RunData, out: Path) -> Path:
    """RR (at the run's threshold) against the pose-prior noise, one line per method (and cell, when the
    run has several); with one noise level only, one point per line and a title saying so."""
    plt = pyplot()
    results = run.results
    averaging = run.eval_config().averaging
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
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
                ys.append(float(level["RR"].mean()) if averaging == "pairs" else float(level.groupby(["dataset", "scene"])["RR"].mean().mean()))
        label = label_of(run, method) + (f" [{cell}]" if len(cells) > 1 else "")
        # distinct, shrinking markers keep coinciding points (e.g. everyone at RR = 1) visible
        ax.plot(xs, ys, marker=MARKERS[k % len(MARKERS)], markersize=9 - 5 * k / max(len(lines), 1), label=label, linestyle="--" if method in run.oracle_methods else "-")
    main = set(results.loc[results["prior_level"] == "main", list(PRIOR_COLUMNS)].itertuples(index=False, name=None))
    ax.set_xticks(range(len(levels)), [f"{r:g}°\n{t * 100:g} cm" + ("\n(tables)" if (r, t) in main else "") for r, t in levels])
    ax.set(xlabel="pose-prior noise (rotation, translation)", ylabel="RR", ylim=(-0.02, 1.02))
    ax.grid(alpha=0.3)
    legend_below(fig, [ax])
    note = "" if len(levels) > 1 else " (only one noise level in this run)"
    suptitle(fig, run, "Registration recall against the pose-prior noise" + note)
    return save(fig, out / "rr_vs_prior_noise.png")


def all_figures(run: RunData, out: Path) -> list[Path]:
    """Every figure the run supports: the two RR curves, and per chosen sample (`compared_samples`: best,
    median, worst by RMSE, a failure) the methods' correspondences side by side and its segments."""
    paths = [rr_vs_threshold(run, out), rr_vs_prior_noise(run, out)]
    methods = compared_methods(run)
    if not methods or run.data_root is None:
        return paths
    for cell, sample_id, why in compared_samples(run):
        paths.append(compare_figure(run, cell, sample_id, methods, why, out))
        segments = segments_figure(run, sample_id, out)
        if segments is not None:
            paths.append(segments)
    return paths
