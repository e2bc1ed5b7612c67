"""Inference-time matching (MATR's): patch-to-node pairs by mutual top-k in coarse feature distance,
then pixel-to-point pairs by mutual top-k in fine cosine similarity inside every matched pair."""

from __future__ import annotations

import torch
from torch import Tensor

from .kpconv import gather
from .losses import feature_distances


def mutual_topk(scores: Tensor, k: int, largest: bool, col_valid: Tensor | None = None) -> Tensor:
    """(B, N, M) bool: entries among the k best of their row AND of their column (invalid columns,
    (B, M) False in `col_valid`, are never chosen)."""
    worst = float("-inf") if largest else float("inf")
    if col_valid is not None:
        scores = scores.masked_fill(~col_valid[:, None, :], worst)
    rows = torch.zeros_like(scores, dtype=torch.bool)
    rows.scatter_(2, scores.topk(min(k, scores.shape[2]), dim=2, largest=largest).indices, True)
    cols = torch.zeros_like(scores, dtype=torch.bool)
    cols.scatter_(1, scores.topk(min(k, scores.shape[1]), dim=1, largest=largest).indices, True)
    mask = rows & cols
    return mask if col_valid is None else mask & col_valid[:, None, :]


def coarse_match(
    img_feats: Tensor, pcd_feats: Tensor, node_valid: Tensor, k: int, threshold: float, min_pairs: int, patch_valid: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """(patch indices, node indices): mutual top-k pairs in feature distance among the valid nodes (and
    the valid patches, where `patch_valid` is given) that are within `threshold`, or the `min_pairs`
    closest of them when fewer are."""
    nodes = torch.nonzero(node_valid).squeeze(1)
    rows = torch.arange(len(img_feats), device=img_feats.device) if patch_valid is None else torch.nonzero(patch_valid).squeeze(1)
    if len(nodes) == 0 or len(rows) == 0:
        empty = torch.zeros(0, dtype=torch.long, device=img_feats.device)
        return empty, empty
    dist = feature_distances(img_feats[rows] if patch_valid is not None else img_feats, pcd_feats[nodes])
    patch, node = torch.nonzero(mutual_topk(dist[None], k, largest=False)[0], as_tuple=True)
    d = dist[patch, node]
    good = d <= threshold
    wanted = min(min_pairs, len(d))
    if int(good.sum()) < wanted:
        good = torch.zeros_like(good)
        good[torch.sort(d, stable=True).indices[:wanted]] = True
    return rows[patch[good]], nodes[node[good]]


def fine_match(
    img_feats: Tensor, pcd_feats: Tensor, patch_tables: list[Tensor], node_patches: Tensor, patches: Tensor, nodes: Tensor, k: int, threshold: float
) -> tuple[Tensor, Tensor, Tensor]:
    """(pixel flat indices, point indices, cosine scores) of the distinct pixel-point pairs that are
    mutual top-k with similarity above `threshold` inside some matched (patch, node) pair, best first.
    `img_feats` (H*W, F) and `pcd_feats` (N, F) are L2-normalised; `patch_tables` the per-level
    pixel tables, `patches` index all levels' patches in order."""
    n_points = len(pcd_feats)
    found_pixels, found_points = [], []
    start = 0
    for table in patch_tables:
        sel = (patches >= start) & (patches < start + len(table))
        if sel.any():
            pix = table[patches[sel] - start]  # (C, Kp)
            pts = node_patches[nodes[sel]]  # (C, Kn)
            sim = img_feats[pix] @ gather(pcd_feats, pts).transpose(1, 2)  # (C, Kp, Kn)
            b, r, c = torch.nonzero(mutual_topk(sim, k, largest=True, col_valid=pts < n_points) & (sim > threshold), as_tuple=True)
            found_pixels.append(pix[b, r])
            found_points.append(pts[b, c])
        start += len(table)
    if not found_pixels:
        empty = torch.zeros(0, dtype=torch.long, device=img_feats.device)
        return empty, empty, img_feats.new_zeros(0)
    keys = torch.unique(torch.cat(found_pixels) * n_points + torch.cat(found_points))  # sorted, distinct
    pixels, points = keys // n_points, keys % n_points
    scores = (img_feats[pixels] * pcd_feats[points]).sum(1)
    order = torch.sort(-scores, stable=True).indices
    return pixels[order], points[order], scores[order]
