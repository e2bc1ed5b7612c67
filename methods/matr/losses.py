"""Circle losses (Sun et al. 2020, in the weighted form of GeoTransformer/MATR) at both levels.

For a matrix of feature distances d with positive and negative masks, each row with at least one of
both contributes
    softplus(logsumexp_pos(s * w_p * (d - m_p)) + logsumexp_neg(s * w_n * (m_n - d))) / s,
w_p = max(0, d - m_p) * scale_p (scale_p = sqrt of the overlap at the coarse level, 1 at the fine),
w_n = max(0, m_n - d), weights detached; the same over columns; the loss is the mean of the row and
column means. With MATR's values the optimum and the margin coincide (0.1 positive, 1.4 negative).

Fidelity (`MatrConfig.fidelity`), as vision3d's `circle_loss` and MATR's loss.py do under "official":
entries outside the positive (negative) mask stay in their logsumexp with a zero logit (each adds 1;
project: left out); the fine level uses squared feature distances (project: Euclidean); coarse
negatives are the pairs whose smaller overlap is below negative_overlap (MATR's loss.py reads the min
overlaps into its max variable; project: the larger).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from .config import MatrConfig

BIG = 1e5  # pushes masked-out entries out of the logsumexp


def feature_distances(a: Tensor, b: Tensor) -> Tensor:
    """(N, M) Euclidean distances between L2-normalised rows of a and b."""
    return torch.sqrt((2.0 - 2.0 * a @ b.t()).clamp(min=0) + 1e-8)


def squared_distances(a: Tensor, b: Tensor) -> Tensor:
    """(N, M) squared Euclidean distances |a|^2 - 2 a.b + |b|^2 (clamped at 0), as vision3d computes them."""
    return ((a * a).sum(1)[:, None] - 2.0 * a @ b.t() + (b * b).sum(1)[None, :]).clamp(min=0)


def circle_loss(
    pos: Tensor, neg: Tensor, dist: Tensor, pos_margin: float, neg_margin: float, log_scale: float, pos_scale: Tensor | None = None, masked_logit: float = -BIG
) -> Tensor:
    """The circle loss of the module docstring; 0 (still attached to the graph) without usable rows.
    `masked_logit` is the logit of the entries outside a mask (-BIG: left out; 0: official)."""
    with torch.no_grad():
        w_pos = (dist - pos_margin).clamp(min=0) * pos
        if pos_scale is not None:
            w_pos = w_pos * pos_scale
        w_neg = (neg_margin - dist).clamp(min=0) * neg
    pos_logits = torch.where(pos, log_scale * w_pos * (dist - pos_margin), torch.full_like(dist, masked_logit))
    neg_logits = torch.where(neg, log_scale * w_neg * (neg_margin - dist), torch.full_like(dist, masked_logit))
    terms = []
    for dim in (1, 0):
        usable = pos.any(dim) & neg.any(dim)
        if usable.any():
            loss = F.softplus(torch.logsumexp(pos_logits, dim) + torch.logsumexp(neg_logits, dim)) / log_scale
            terms.append(loss[usable].mean())
    if not terms:
        return dist.sum() * 0.0
    return torch.stack(terms).mean()


def coarse_loss(img_feats: Tensor, pcd_feats: Tensor, patches: Tensor, nodes: Tensor, min_overlap: Tensor, max_overlap: Tensor, config: MatrConfig) -> Tensor:
    """Circle loss over all (patch, node) pairs: positives where the smaller of the two overlaps
    exceeds positive_overlap (weighted by its square root), negatives where the larger (official: the
    smaller) is below negative_overlap (pairs without overlap included)."""
    official = config.fidelity == "official"
    dist = feature_distances(img_feats, pcd_feats)
    lo = torch.zeros_like(dist)
    hi = torch.zeros_like(dist)
    lo[patches, nodes] = min_overlap
    hi[patches, nodes] = min_overlap if official else max_overlap
    pos = lo > config.positive_overlap
    return circle_loss(
        pos, hi < config.negative_overlap, dist, config.positive_margin, config.negative_margin, config.coarse_log_scale, torch.sqrt(lo), masked_logit(config)
    )


def fine_loss(img_feats: Tensor, pcd_feats: Tensor, dist_3d: Tensor, dist_2d: Tensor, config: MatrConfig) -> Tensor:
    """Circle loss among the sampled GT pixels (rows) and points (columns): positives within both GT
    radii, negatives beyond the 3D or the 2D negative radius; `dist_3d`/`dist_2d` are their (M, M)
    geometric distances; feature distances squared under official fidelity."""
    pos = (dist_3d < config.gt_radius_3d) & (dist_2d < config.gt_radius_2d)
    neg = (dist_3d > config.fine_negative_radius_3d) | (dist_2d > config.fine_negative_radius_2d)
    dist = squared_distances(img_feats, pcd_feats) if config.fidelity == "official" else feature_distances(img_feats, pcd_feats)
    return circle_loss(pos, neg, dist, config.positive_margin, config.negative_margin, config.fine_log_scale, masked_logit=masked_logit(config))


def masked_logit(config: MatrConfig) -> float:
    """The logit of masked-out entries: 0 (official, each adds 1 to the logsumexp) or -BIG (project)."""
    return 0.0 if config.fidelity == "official" else -BIG
