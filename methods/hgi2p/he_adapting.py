"""HE-adapting: fine features refined by messages along the heterogeneous edges (Sec. 4.3, Eqs. 6-9).

Step 1, messages (Eq. 6): region i's message m^I_i = Attention(f^I_i W^I_v, f^P W^P_v, f^P W^P_v)
over its own linked 3D regions only, each key weighted by i's row of E^: softmax_j(q_i k_j / sqrt(c) +
log E^_ij) with E^_ij = 0 excluded, so at a flat attention it is W^P_v g^P_i, the E^-weighted mean of
i's linked 3D vertex features (the paper's one-key reading), and learnt attention re-weights the links;
a region without links gets a zero message. m^P_j likewise over j's column of E^.
Step 2, interaction: inside each region, the tokens H = [F, m] (a pixel's or point's feature and its
region's message, 2c wide) go through single-head self-attention with W^Q, W^K, W^V in R^{2c x c};
G = (1 - beta) F + beta * Attention. Pixels and points outside every region keep F.

Batching: tokens are sorted by region; the regions of one size class (token counts within a factor of
sqrt(2): two classes per octave) go into one padded (R_k, L_k, 2c) tensor with a key mask and one
chunked `scaled_dot_product_attention` (`attention`), so padding costs at most 2x the exact scores and
the Python loop runs over the size classes (about 2 log2 of the largest region), never over regions. `loop` is the demo's per-region loop, the reference the batched form is
tested and timed against.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .attention import chunked_attention


def linked_attention(queries: Tensor, keys: Tensor, edges: Tensor) -> Tensor:
    """(R, C): per row r of `edges` (R, S) the attention of queries[r] over the keys (S, C) (keys are the
    values) with the logits biased by log edges[r] (zero entries take no part); zero for a row without
    edges."""
    linked = edges > 0
    has = linked.any(1, keepdim=True)
    bias = torch.where(linked, edges.clamp(min=1e-12).log(), torch.where(has, -torch.inf, 0.0))
    out = F.scaled_dot_product_attention(queries[None, None], keys[None, None], keys[None, None], attn_mask=bias[None, None])[0, 0]
    return out * has


def by_region(region: Tensor, n: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The tokens with region >= 0 in region order: (their rows, their region, their slot in it) and
    the (n,) token count of every region."""
    rows = torch.nonzero(region >= 0).squeeze(1)
    order = rows[torch.sort(region[rows], stable=True).indices]
    owner = region[order]
    counts = torch.bincount(owner, minlength=n)
    slot = torch.arange(len(order), device=region.device) - (torch.cumsum(counts, 0) - counts)[owner]
    return order, owner, slot, counts


class RegionSelfAttention(nn.Module):
    """Single-head self-attention of [feature, message] tokens inside each region, mixed with beta."""

    def __init__(self, dim: int, beta: float, budget: int):
        super().__init__()
        self.beta, self.budget = beta, budget
        self.q, self.k, self.v = (nn.Linear(2 * dim, dim, bias=False) for _ in range(3))

    def attend(self, tokens: Tensor, key_mask: Tensor | None = None) -> Tensor:
        """Attention of tokens (..., L, 2c) among themselves -> (..., L, c)."""
        return chunked_attention(self.q(tokens), self.k(tokens), self.v(tokens), self.budget, key_mask)

    def forward(self, features: Tensor, region: Tensor, messages: Tensor) -> Tensor:
        """G for features (K, c) with regions (K,) (-1 = none) and region messages (R, c), batched: the
        regions of each size class (token counts within a factor of sqrt(2)) in one padded attention."""
        order, owner, slot, counts = by_region(region, len(messages))
        if len(order) == 0:
            return features
        tokens = torch.cat([features[order], messages[owner]], 1)
        attended = tokens.new_empty((len(order), features.shape[1]))
        size_class = torch.ceil(2 * torch.log2(counts.clamp(min=1).to(torch.float32))).long()
        for cls in torch.unique(size_class[counts > 0]).tolist():
            members = torch.nonzero((size_class == cls) & (counts > 0)).squeeze(1)
            local = torch.full_like(counts, -1)
            local[members] = torch.arange(len(members), device=counts.device)
            rows = torch.nonzero(local[owner] >= 0).squeeze(1)
            width = int(counts[members].max())
            padded = tokens.new_zeros((len(members), width, tokens.shape[1]))
            padded[local[owner[rows]], slot[rows]] = tokens[rows]
            keys = torch.arange(width, device=counts.device)[None] < counts[members][:, None]
            attended[rows] = self.attend(padded, keys)[local[owner[rows]], slot[rows]]
        mixed = (1 - self.beta) * features[order] + self.beta * attended
        return features.index_copy(0, order, mixed)

    def loop(self, features: Tensor, region: Tensor, messages: Tensor) -> Tensor:
        """`forward` one region at a time (the demo's loop): the reference for tests and the bench."""
        out = features.clone()
        for r in range(len(messages)):
            rows = torch.nonzero(region == r).squeeze(1)
            if len(rows):
                tokens = torch.cat([features[rows], messages[r].expand(len(rows), -1)], 1)
                out[rows] = (1 - self.beta) * features[rows] + self.beta * self.attend(tokens)
        return out


class HEAdapting(nn.Module):
    """Messages along E^ (step 1), then region self-attention on both sides (step 2)."""

    def __init__(self, dim: int, beta: float, budget: int):
        super().__init__()
        self.w_image = nn.Linear(dim, dim, bias=False)  # W^I_v
        self.w_points = nn.Linear(dim, dim, bias=False)  # W^P_v
        self.image = RegionSelfAttention(dim, beta, budget)
        self.points = RegionSelfAttention(dim, beta, budget)

    def messages(self, v2d: Tensor, v3d: Tensor, edges: Tensor) -> tuple[Tensor, Tensor]:
        """(m^I (M, c), m^P (N, c)) from the vertex features and the row-normalised E^ (M, N): each
        region's message from its own linked regions (module docstring)."""
        image, points = self.w_image(v2d), self.w_points(v3d)
        return linked_attention(image, points, edges), linked_attention(points, image, edges.t())

    def forward(self, pixels: Tensor, pixel_region: Tensor, points: Tensor, point_region: Tensor, v2d: Tensor, v3d: Tensor, edges: Tensor) -> tuple[Tensor, Tensor]:
        """Adapted (pixels, points) features; `pixel_region` -1 for pixels not refined."""
        if edges.numel() == 0:
            return pixels, points
        m2d, m3d = self.messages(v2d, v3d, edges)
        return self.image(pixels, pixel_region, m2d), self.points(points, point_region, m3d)
