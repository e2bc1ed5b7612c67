"""Per dataset/scene/split statistics of a data root (for `i2pbench inspect`)."""

from __future__ import annotations

import os

import pandas as pd

from .reader import SampleReader
from .segment.stats import segment_stats

GRAPH_COLUMNS = ("segments2d", "segments3d", "edges_per_segment", "mean_best_iou")


def sample_table(root: str | os.PathLike, datasets=None, scenes=None) -> pd.DataFrame:
    """One row per sample: ids, n_points, overlap and, for segmented samples, graph statistics."""
    rows = []
    for sample in SampleReader(root, datasets=datasets, scenes=scenes):
        stats = segment_stats(sample)
        rows.append(
            {
                "sample_id": sample.sample_id,
                "dataset": sample.dataset,
                "scene": sample.scene,
                "split": sample.split,
                "n_points": len(sample.points),
                "overlap": sample.overlap,
                **{k: stats[k] for k in GRAPH_COLUMNS},
            }
        )
    return pd.DataFrame(rows, columns=["sample_id", "dataset", "scene", "split", "n_points", "overlap", *GRAPH_COLUMNS])


def scene_summary(samples: pd.DataFrame) -> pd.DataFrame:
    """Samples, mean points, mean overlap (and mean graph statistics when segmented) per dataset/scene/split."""
    aggregations = {"samples": ("sample_id", "size"), "mean_points": ("n_points", "mean"), "mean_overlap": ("overlap", "mean")}
    if samples[list(GRAPH_COLUMNS)].notna().any().any():
        aggregations.update({k: (k, "mean") for k in GRAPH_COLUMNS})
    return samples.groupby(["dataset", "scene", "split"], sort=True).agg(**aggregations).reset_index()
