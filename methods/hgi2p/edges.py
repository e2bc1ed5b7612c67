"""Predicted heterogeneous edges and their precision against the GT edges.

Predicted edges of a sample: the (2D segment id, 3D segment id) pairs whose row-normalised E^ is at
least `edge_threshold` (0.1), as a structured edge array (`i2pbench.sample.EDGE_DTYPE`, `iou` holding
the E^ value). Edge precision of a sample: the share of its predicted edges that are GT edges (IoU of
the 2D segment and the 3D segment projected with the GT pose above 0); NaN without a predicted edge.
A table's value is the mean over each scene's samples (NaN left out), then over the scenes.
"""

from __future__ import annotations

import numpy as np

from i2pbench.sample import edges_array


def predicted_edges(edges: np.ndarray, ids_2d: np.ndarray, ids_3d: np.ndarray, threshold: float) -> np.ndarray:
    """The entries of the row-normalised E^ (M, N) at least `threshold` (and above 0) as an edge array of
    segment ids, sorted by (i, j)."""
    rows, cols = np.nonzero((edges >= threshold) & (edges > 0))
    return edges_array(ids_2d[rows], ids_3d[cols], edges[rows, cols].astype(np.float32))


def edge_precision(predicted: np.ndarray, truth: np.ndarray) -> float:
    """The share of `predicted` (i, j) pairs that are among the GT edges with IoU > 0; NaN for none."""
    if len(predicted) == 0:
        return float("nan")
    true = {(int(i), int(j)) for i, j, iou in zip(truth["i"], truth["j"], truth["iou"]) if iou > 0}
    return float(np.mean([(int(i), int(j)) in true for i, j in zip(predicted["i"], predicted["j"])]))
