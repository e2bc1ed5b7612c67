"""The cross-modal transformer on coarse image patches and point nodes (MATR's fusion module).

Tokens: projected features plus Fourier encodings of the patch centres (in [-1, 1] image coordinates)
and of the node positions (centred on their mean). Each block is one attention layer shared by both
modalities, as in MATR: a "self" block attends each modality to itself, a "cross" block the image to
the points and then the points to the updated image. Layers are post-norm (attention, then a 2x MLP,
each with a residual and LayerNorm) and use `scaled_dot_product_attention`.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from .positional import FourierEncoding


class AttentionLayer(nn.Module):
    """Multi-head attention of queries x to memory m, then a feed-forward network."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q, self.k, self.v, self.out = (nn.Linear(dim, dim) for _ in range(4))
        self.norm1 = nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, 2 * dim), nn.ReLU(), nn.Linear(2 * dim, dim))
        self.norm2 = nn.LayerNorm(dim)

    def _split(self, x: Tensor) -> Tensor:
        n, d = x.shape
        return x.view(n, self.heads, d // self.heads).transpose(0, 1)  # (heads, N, d/heads)

    def forward(self, x: Tensor, m: Tensor) -> Tensor:
        """(N, dim) queries, (M, dim) memory -> (N, dim)."""
        att = F.scaled_dot_product_attention(self._split(self.q(x)), self._split(self.k(m)), self._split(self.v(m)))
        x = self.norm1(x + self.out(att.transpose(0, 1).reshape(x.shape)))
        return self.norm2(x + self.ffn(x))


class CrossModalTransformer(nn.Module):
    """Fuses (P, C_img) patch features and (N, C_pcd) node features into (P, dim) and (N, dim)."""

    def __init__(self, img_dim: int, pcd_dim: int, dim: int, heads: int, blocks: tuple[str, ...], frequencies: int, grouped_fourier: bool = False):
        super().__init__()
        self.blocks = blocks
        self.img_in, self.pcd_in = nn.Linear(img_dim, dim), nn.Linear(pcd_dim, dim)
        self.img_pos = FourierEncoding(2, dim, frequencies, grouped_fourier)
        self.pcd_pos = FourierEncoding(3, dim, frequencies, grouped_fourier)
        self.layers = nn.ModuleList(AttentionLayer(dim, heads) for _ in blocks)
        self.out = nn.Linear(dim, dim)

    def forward(self, img_feats: Tensor, img_xy: Tensor, pcd_feats: Tensor, pcd_xyz: Tensor) -> tuple[Tensor, Tensor]:
        img = self.img_in(img_feats) + self.img_pos(img_xy)
        pcd = self.pcd_in(pcd_feats) + self.pcd_pos(pcd_xyz - pcd_xyz.mean(0))
        for kind, layer in zip(self.blocks, self.layers):
            if kind == "self":
                img, pcd = layer(img, img), layer(pcd, pcd)
            else:
                img = layer(img, pcd)
                pcd = layer(pcd, img)
        return self.out(img), self.out(pcd)
