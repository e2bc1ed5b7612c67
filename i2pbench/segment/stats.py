"""Statistics of a sample's segments and GT edges (for `i2pbench inspect` and reports)."""

from __future__ import annotations

import numpy as np

from ..sample import Sample


def best_iou(edges: np.ndarray, side: str, n: int) -> np.ndarray:
    """Highest edge IoU of each segment 0..n-1 on one side (`"i"`: 2D ids, `"j"`: 3D ids); 0 without an edge."""
    best = np.zeros(n, np.float32)
    if edges is not None and len(edges):
        np.maximum.at(best, edges[side].astype(np.int64), edges["iou"])
    return best


def segment_stats(sample: Sample) -> dict[str, float | int]:
    """Counts and edge quality of one segmented sample (NaN entries when it carries no segments).

    `mean_best_iou`: mean over the 3D segments that have an edge (those in view) of their best IoU;
    `mean_best_iou_2d`: the same over 2D segments; `edges_per_segment`: edges per 3D segment in view;
    `labelled_points`: share of cloud points with a 3D segment; `labelled_pixels`: share of pixels with a
    2D segment.
    """
    if sample.seg2d is None or sample.seg3d is None or sample.edges is None:
        keys = ("segments2d", "segments3d", "segments3d_in_view", "edges", "edges_per_segment", "mean_best_iou", "mean_best_iou_2d", "labelled_points", "labelled_pixels")
        return {k: float("nan") for k in keys}
    ids2d, ids3d = np.unique(sample.seg2d[sample.seg2d > 0]), np.unique(sample.seg3d[sample.seg3d >= 0])
    n2 = int(sample.seg2d.max()) + 1
    n3 = int(sample.seg3d.max()) + 1 if len(ids3d) else 0
    best3 = best_iou(sample.edges, "j", n3)[ids3d]
    best2 = best_iou(sample.edges, "i", n2)[ids2d]
    in_view = best3 > 0
    return {
        "segments2d": int(len(ids2d)),
        "segments3d": int(len(ids3d)),
        "segments3d_in_view": int(in_view.sum()),
        "edges": int(len(sample.edges)),
        "edges_per_segment": float(len(sample.edges) / in_view.sum()) if in_view.any() else 0.0,
        "mean_best_iou": float(best3[in_view].mean()) if in_view.any() else 0.0,
        "mean_best_iou_2d": float(best2[best2 > 0].mean()) if (best2 > 0).any() else 0.0,
        "labelled_points": float((sample.seg3d >= 0).mean()) if len(sample.seg3d) else 0.0,
        "labelled_pixels": float((sample.seg2d > 0).mean()),
    }
