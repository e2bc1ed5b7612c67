"""The heterogeneous graph's vertex features and affinities (torch).

Vertex features: the mean of the L2-normalised fine features over each 2D / 3D region (the paper:
`torch.mean(F[mask])`), or the demo's sample at the region's centre pixel / point; L2-normalised
again. Affinities exp(-alpha d^2): on vertex features (alpha = 1.6; E_I2I, E_P2P, E~_I2P) and, for the
demo's distance-based paths, on pixel distances between segment centres (alpha_pos = 0.016 /px^2;
3D centres projected with the prior). E~_I2P is masked by the prior mask in both forms.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor


def region_means(features: Tensor, region: Tensor, n: int) -> Tensor:
    """(n, C) mean of the rows of `features` (K, C) in each region 0..n-1 (`region` (K,), -1 = none)."""
    keep = region >= 0
    sums = features.new_zeros((n, features.shape[1])).index_add_(0, region[keep], features[keep])
    counts = torch.bincount(region[keep], minlength=n).clamp(min=1)
    return sums / counts[:, None].to(features.dtype)


def vertex_features(features: Tensor, region: Tensor, centres: Tensor, n: int, how: str) -> Tensor:
    """(n, C) L2-normalised vertex features: the region mean ("mean") or the feature at each region's
    centre row ("centre", `centres` (n,))."""
    pooled = region_means(features, region, n) if how == "mean" else features[centres]
    return F.normalize(pooled, dim=1)


def affinity(a: Tensor, b: Tensor, alpha: float) -> Tensor:
    """(len(a), len(b)) exp(-alpha ||a_i - b_j||^2) (squared distances without a square root, so the
    gradient is finite where a_i = b_j)."""
    squared = (a.square().sum(1)[:, None] + b.square().sum(1)[None] - 2 * a @ b.t()).clamp(min=0)
    return torch.exp(-alpha * squared)


@dataclass
class Affinities:
    """The graph's adjacency matrices: E_I2I (M, M), E_P2P (N, N), E~_I2P (M, N) (masked), from vertex
    features (`*`) and from centre distances (`*_pos`, None unless a distance path needs them)."""

    i2i: Tensor
    p2p: Tensor
    i2p: Tensor
    i2i_pos: Tensor | None = None
    p2p_pos: Tensor | None = None
    i2p_pos: Tensor | None = None


def affinities(v2d: Tensor, v3d: Tensor, centres_2d: Tensor, projected_3d: Tensor, mask: Tensor, alpha: float, alpha_pos: float, positions: bool) -> Affinities:
    """Feature affinities of the vertex features and, with `positions`, distance affinities of the
    centres (stored pixels); E~_I2P is multiplied by the prior mask."""
    found = Affinities(affinity(v2d, v2d, alpha), affinity(v3d, v3d, alpha), affinity(v2d, v3d, alpha) * mask)
    if positions:
        found.i2i_pos = affinity(centres_2d, centres_2d, alpha_pos)
        found.p2p_pos = affinity(projected_3d, projected_3d, alpha_pos)
        found.i2p_pos = affinity(centres_2d, projected_3d, alpha_pos) * mask
    return found
