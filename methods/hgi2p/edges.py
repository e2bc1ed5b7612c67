"""Predicted heterogeneous edges: the (2D segment id, 3D segment id) pairs whose raw E^ (the predicted
IoU, before the row normalisation) is at least `edge_threshold` (0.1), as a structured edge array
(`i2pbench.sample.EDGE_DTYPE`, `iou` holding the E^ value). The decision reads each pair's own score,
so it does not depend on how many pairs of its row the prior mask keeps (a threshold on the
row-normalised E^ passes every pair of a flat row of at most 1 / threshold pairs and none of a longer
one). `HgI2P.predict` returns them in `Prediction.edges`; the scorer's edge precision
(`i2pbench.metrics.edge_precision`) compares them with the sample's GT edges.
"""

from __future__ import annotations

import numpy as np

from i2pbench.sample import edges_array


def predicted_edges(edges: np.ndarray, ids_2d: np.ndarray, ids_3d: np.ndarray, threshold: float) -> np.ndarray:
    """The entries of the raw E^ (M, N) at least `threshold` (and above 0) as an edge array of
    segment ids, sorted by (i, j)."""
    rows, cols = np.nonzero((edges >= threshold) & (edges > 0))
    return edges_array(ids_2d[rows], ids_3d[cols], edges[rows, cols].astype(np.float32))
