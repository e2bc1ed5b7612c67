"""Drawing segments for people: 2D segments over the image, 3D segments projected by the GT pose in the
colour of their best-matching 2D segment, and the heterogeneous edges between them.

`draw_graph(ax, sample)` fills one matplotlib axis (used by `i2pbench show`); `overlay_segments` and
`segment_palette` give plain RGB arrays for other uses.
"""

from __future__ import annotations

import numpy as np
from skimage.segmentation import find_boundaries

from ..geometry import projected_cloud
from ..sample import Sample
from .stats import segment_stats

UNMATCHED = np.array([128, 128, 128], np.uint8)


def segment_palette(n: int) -> np.ndarray:
    """(n + 1) x 3 uint8 distinct colours for labels 0..n (0 is black): hues spaced by the golden ratio."""
    from matplotlib.colors import hsv_to_rgb

    k = np.arange(n + 1)
    hsv = np.stack([(k * 0.618034) % 1.0, 0.55 + 0.35 * (k % 3) / 2, 0.95 - 0.25 * (k % 2)], axis=1)
    rgb = np.round(hsv_to_rgb(hsv) * 255).astype(np.uint8)
    rgb[0] = 0
    return rgb


def overlay_segments(image: np.ndarray, seg2d: np.ndarray, alpha: float = 0.45, boundaries: bool = True) -> np.ndarray:
    """The image blended with a colour per 2D segment (label 0 left as is), with white region borders."""
    palette = segment_palette(int(seg2d.max()))
    colour = palette[seg2d].astype(np.float32)
    out = image.astype(np.float32)
    labelled = seg2d > 0
    out[labelled] = (1 - alpha) * out[labelled] + alpha * colour[labelled]
    if boundaries:
        out[find_boundaries(seg2d, mode="inner")] = 255
    return np.round(out).astype(np.uint8)


def best_match_2d(edges: np.ndarray, n_segments3d: int) -> np.ndarray:
    """For each 3D segment 0..n-1, the 2D segment of its highest-IoU edge (0 when it has none)."""
    match = np.zeros(n_segments3d, np.int64)
    if edges is None or len(edges) == 0:
        return match
    order = np.lexsort((-edges["iou"], edges["j"]))
    first = np.ones(len(order), bool)
    first[1:] = edges["j"][order][1:] != edges["j"][order][:-1]
    match[edges["j"][order][first]] = edges["i"][order][first]
    return match


def draw_graph(ax, sample: Sample, max_points: int = 50000, draw_edges: bool = True, min_edge_iou: float = 0.1) -> None:
    """On a matplotlib axis: the image with its 2D segments, the visible cloud points (GT pose) coloured by
    the best-matching 2D segment of their 3D segment (grey: no edge), and, with `draw_edges`, a line from
    each 3D segment's projected centre to the centre of every 2D segment it shares an edge of IoU >=
    `min_edge_iou` with (width by IoU)."""

    seg2d, seg3d, edges = sample.seg2d, sample.seg3d, sample.edges
    ax.imshow(overlay_segments(sample.image, seg2d))
    n3 = int(seg3d.max()) + 1 if len(seg3d) else 0
    palette = segment_palette(int(seg2d.max()))
    match = best_match_2d(edges, n3)
    uv, _, idx = projected_cloud(sample, max_points)
    ids = seg3d[idx]
    colours = np.tile(UNMATCHED, (len(idx), 1))
    labelled = ids >= 0
    has_match = labelled.copy()
    has_match[labelled] = match[ids[labelled]] > 0
    colours[has_match] = palette[match[ids[has_match]]]
    ax.scatter(uv[labelled, 0], uv[labelled, 1], c=colours[labelled] / 255.0, s=0.8, linewidths=0)
    if draw_edges and edges is not None and len(edges):
        rows, cols = np.nonzero(seg2d)
        counts = np.bincount(seg2d[rows, cols], minlength=int(seg2d.max()) + 1).astype(float)
        centre2d = np.stack([np.bincount(seg2d[rows, cols], cols, len(counts)), np.bincount(seg2d[rows, cols], rows, len(counts))], 1) / np.maximum(counts, 1)[:, None]
        n_in_view = np.bincount(ids[labelled], minlength=n3).astype(float)
        centre3d = np.stack([np.bincount(ids[labelled], uv[labelled, 0], n3), np.bincount(ids[labelled], uv[labelled, 1], n3)], 1) / np.maximum(n_in_view, 1)[:, None]
        for e in edges[edges["iou"] >= min_edge_iou]:
            if n_in_view[e["j"]] == 0:
                continue
            (u0, v0), (u1, v1) = centre3d[e["j"]], centre2d[e["i"]]
            ax.plot([u0, u1], [v0, v1], color="white", linewidth=0.5 + 2.5 * float(e["iou"]), alpha=0.85)
            ax.plot([u0], [v0], marker="o", markersize=3, color="black")
    stats = segment_stats(sample)
    ax.set_title(
        f"{stats['segments2d']} 2D / {stats['segments3d']} 3D segments, {stats['edges']} edges, "
        f"mean best IoU {stats['mean_best_iou']:.2f} (3D segments in view: {stats['segments3d_in_view']})",
        fontsize=9,
    )
