"""Rigid KPConv (Thomas et al. 2019) over precomputed neighbour tables, and its blocks.

A query point q with support neighbours s_j (features f_j) gets
    out(q) = (1 / n_q) * sum_j sum_k max(0, 1 - |s_j - q - x_k| / sigma) * f_j @ W_k
with K fixed kernel points x_k, n_q counting the valid (non-padding) neighbours (project fidelity) or,
as vision3d does, the neighbours whose input features sum to more than 0 (official; at least 1 either
way). The kernel points are the centre plus K-1 points spread evenly (Fibonacci lattice) on a sphere of
2/3 of the radius: a deterministic stand-in for KPConv's energy-optimised dispositions. Official
fidelity keeps them in the state dict (`kernel`), so a checkpoint brings its own dispositions, and
adds the biases of `LayerStyle`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .layers import LayerStyle

SHELL = 2.0 / 3.0  # kernel point sphere, in units of the convolution radius


def kernel_points(radius: float, count: int) -> np.ndarray:
    """(count, 3) kernel points: the origin, then count-1 points on a Fibonacci sphere of SHELL * radius."""
    n = count - 1
    if n <= 0:
        return np.zeros((1, 3))
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = k * math.pi * (3 - math.sqrt(5))
    r = np.sqrt(1 - z * z)
    shell = np.stack([r * np.cos(phi), r * np.sin(phi), z], 1) * SHELL * radius
    return np.concatenate([np.zeros((1, 3)), shell])


def gather(feats: Tensor, index: Tensor) -> Tensor:
    """Rows of `feats` at `index` (any shape), index len(feats) giving a zero row (the padding)."""
    padded = torch.cat([feats, feats.new_zeros((1,) + feats.shape[1:])], 0)
    return padded[index]


class PointNorm(nn.Module):
    """GroupNorm over the points of one cloud: (N, C) features as one (1, C, N) sample."""

    def __init__(self, channels: int, style: LayerStyle):
        super().__init__()
        self.norm = style.norm(channels)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(x.t().unsqueeze(0)).squeeze(0).t()


class KPConv(nn.Module):
    """The rigid kernel point convolution of the module docstring."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, radius: float, sigma: float, style: LayerStyle):
        super().__init__()
        self.sigma = sigma
        self.count_positive = style.official  # normalise by the neighbours with a positive feature sum
        self.register_buffer("kernel", torch.from_numpy(kernel_points(radius, kernel_size)).float(), persistent=style.official)
        self.weights = nn.Parameter(torch.empty(kernel_size, in_channels, out_channels))
        nn.init.kaiming_uniform_(self.weights, a=math.sqrt(5))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if style.bias else None

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor) -> Tensor:
        """(M, C_out) features at the M queries from the (N, C_in) support features; `neighbors` (M, H)
        indexes the support, N = padding."""
        valid = neighbors < len(s_points)
        offsets = gather(s_points, neighbors) - q_points[:, None, :]  # (M, H, 3)
        # |o - x_k|^2 expanded: no (M, H, K, 3) intermediate
        sq = (offsets * offsets).sum(-1, keepdim=True) - 2 * offsets @ self.kernel.t() + (self.kernel * self.kernel).sum(1)
        distance = sq.clamp(min=0).sqrt()  # (M, H, K)
        influence = F.relu(1 - distance / self.sigma) * valid[..., None]
        feats = gather(s_feats, neighbors)  # (M, H, C_in)
        weighted = torch.einsum("mhk,mhc->mkc", influence, feats)  # (M, K, C_in)
        out = torch.einsum("mkc,kcd->md", weighted, self.weights)
        counted = feats.sum(-1) > 0 if self.count_positive else valid
        out = out / counted.sum(1, keepdim=True).clamp(min=1)
        return out if self.bias is None else out + self.bias


class UnaryBlock(nn.Module):
    """Linear -> GroupNorm -> LeakyReLU (no activation with `act=False`)."""

    def __init__(self, in_channels: int, out_channels: int, style: LayerStyle, act: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels, bias=style.bias)
        self.norm = PointNorm(out_channels, style)
        self.act = style.act() if act else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.norm(self.linear(x)))


class KPConvBlock(nn.Module):
    """KPConv -> GroupNorm -> LeakyReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, radius: float, sigma: float, style: LayerStyle):
        super().__init__()
        self.conv = KPConv(in_channels, out_channels, kernel_size, radius, sigma, style)
        self.norm = PointNorm(out_channels, style)
        self.act = style.act()

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor) -> Tensor:
        return self.act(self.norm(self.conv(q_points, s_points, s_feats, neighbors)))


class KPResidualBlock(nn.Module):
    """Bottleneck: unary (C_out/4) -> KPConv block -> unary (C_out), plus a shortcut (max-pooled over
    the neighbours when `strided`, i.e. when the queries are the next stage's points)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, radius: float, sigma: float, style: LayerStyle, strided: bool = False):
        super().__init__()
        mid = max(out_channels // 4, 1)
        self.strided = strided
        self.unary1 = UnaryBlock(in_channels, mid, style)
        self.conv = KPConvBlock(mid, mid, kernel_size, radius, sigma, style)
        self.unary2 = UnaryBlock(mid, out_channels, style, act=False)
        self.shortcut = UnaryBlock(in_channels, out_channels, style, act=False) if in_channels != out_channels else nn.Identity()
        self.act = style.act()

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor) -> Tensor:
        residual = self.unary2(self.conv(q_points, s_points, self.unary1(s_feats), neighbors))
        shortcut = gather(s_feats, neighbors).max(1).values if self.strided else s_feats
        return self.act(residual + self.shortcut(shortcut))
