"""Per dataset/scene/split statistics of a data root, read from the light columns only."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .arrow_codec import split_list, split_struct_list
from .reader import find_parts
from .sample import EDGE_DTYPE

LIGHT_COLUMNS = ["sample_id", "dataset", "scene", "split", "points", "overlap", "seg3d", "edges"]


def graph_stats(seg3d: np.ndarray | None, edges: np.ndarray | None) -> dict[str, float]:
    """3D segments, edges per 3D segment and mean best IoU of one sample (NaN when not segmented)."""
    if seg3d is None or edges is None:
        return {"segments3d": np.nan, "edges_per_segment": np.nan, "mean_best_iou": np.nan}
    ids = np.unique(seg3d[seg3d >= 0])
    best = pd.Series(edges["iou"]).groupby(edges["j"]).max() if len(edges) else pd.Series(dtype=float)
    return {
        "segments3d": float(len(ids)),
        "edges_per_segment": len(edges) / len(ids) if len(ids) else 0.0,
        "mean_best_iou": float(best.reindex(ids, fill_value=0.0).mean()) if len(ids) else np.nan,
    }


def sample_table(root: str | os.PathLike, datasets=None, scenes=None) -> pd.DataFrame:
    """One row per sample: ids, n_points, overlap and graph statistics."""
    frames = []
    for part in find_parts(root, datasets, scenes):
        table = pq.read_table(part, columns=LIGHT_COLUMNS)
        seg3d = split_list(table["seg3d"])
        edges = split_struct_list(table["edges"], EDGE_DTYPE)
        df = table.select(["sample_id", "dataset", "scene", "split", "overlap"]).to_pandas()
        df["n_points"] = pc.list_value_length(table["points"]).to_numpy()
        graph = pd.DataFrame([graph_stats(s, e) for s, e in zip(seg3d, edges)], index=df.index)
        frames.append(pd.concat([df, graph], axis=1))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=LIGHT_COLUMNS)


def scene_summary(samples: pd.DataFrame) -> pd.DataFrame:
    """Samples, mean points, mean overlap (and graph statistics when present) per dataset/scene/split."""
    grouped = samples.groupby(["dataset", "scene", "split"], sort=True)
    out = grouped.agg(
        samples=("sample_id", "size"),
        mean_points=("n_points", "mean"),
        mean_overlap=("overlap", "mean"),
        segments3d=("segments3d", "mean"),
        edges_per_segment=("edges_per_segment", "mean"),
        mean_best_iou=("mean_best_iou", "mean"),
    ).reset_index()
    if out[["segments3d", "edges_per_segment", "mean_best_iou"]].isna().all().all():
        out = out.drop(columns=["segments3d", "edges_per_segment", "mean_best_iou"])
    return out
