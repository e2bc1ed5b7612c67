"""The point backbone: a KPConv encoder-decoder over the stages of a `PointPyramid` (as MATR's, after
GeoTransformer's). Stage s runs at radius base_voxel * kpconv_radius * 2**s with
point_init_dim * 2**(s+1) channels; the last stage's features are the coarse node features, the
decoder upsamples back to stage 0 (the input points) for the fine point features."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .config import MatrConfig
from .kpconv import KPConvBlock, KPResidualBlock, UnaryBlock, gather
from .layers import LayerStyle


@dataclass
class PyramidTensors:
    """A `PointPyramid` as torch tensors on the model's device (see pointcloud.PointPyramid)."""

    points: list[Tensor]
    neighbors: list[Tensor]
    pooling: list[Tensor]
    upsampling: list[Tensor]
    upsampling_weights: list[Tensor]


def stage_channels(config: MatrConfig) -> list[int]:
    """Output channels of every encoder stage."""
    return [config.point_init_dim * 2 ** (s + 1) for s in range(config.num_stages)]


def upsample(feats: Tensor, index: Tensor, weights: Tensor) -> Tensor:
    """Weighted interpolation: (M, C) from the (N, C) coarser features at `index` (M, k), N = padding
    (a zero row; its weight is 0)."""
    return (gather(feats, index) * weights[..., None]).sum(1)


class PointBackbone(nn.Module):
    """KPConv U-Net: `forward` returns (coarse node features, fine point features)."""

    def __init__(self, config: MatrConfig, in_channels: int):
        super().__init__()
        channels = stage_channels(config)
        style, k = LayerStyle.of(config), config.kernel_size
        radius = [config.base_voxel * config.kpconv_radius * 2**s for s in range(config.num_stages)]
        sigma = [config.base_voxel * config.kpconv_sigma * 2**s for s in range(config.num_stages)]
        self.stages = nn.ModuleList()
        first = channels[0] // 2
        self.stages.append(nn.ModuleList([
            KPConvBlock(in_channels, first, k, radius[0], sigma[0], style),
            KPResidualBlock(first, channels[0], k, radius[0], sigma[0], style),
        ]))  # fmt: skip
        for s in range(1, config.num_stages):
            prev, cur = channels[s - 1], channels[s]
            self.stages.append(nn.ModuleList([
                KPResidualBlock(prev, prev, k, radius[s - 1], sigma[s - 1], style, strided=True),
                KPResidualBlock(prev, cur, k, radius[s], sigma[s], style),
                KPResidualBlock(cur, cur, k, radius[s], sigma[s], style),
            ]))  # fmt: skip
        # decoder s (from stage s+1 back to stage s): concat(upsampled, skip) -> stage s channels
        self.decoders = nn.ModuleList(UnaryBlock(channels[s + 1] + channels[s], channels[s], style) for s in range(config.num_stages - 1))
        self.out_proj = nn.Linear(channels[0], config.fine_dim)

    def forward(self, feats: Tensor, pyramid: PyramidTensors) -> tuple[Tensor, Tensor]:
        """(N_nodes, C_coarse) and (N_points, fine_dim) features from (N_points, C_in) input features."""
        pts, nbr = pyramid.points, pyramid.neighbors
        skips = []
        for s, blocks in enumerate(self.stages):
            for b, block in enumerate(blocks):
                if s > 0 and b == 0:  # strided: stage s-1 -> stage s
                    feats = block(pts[s], pts[s - 1], feats, pyramid.pooling[s - 1])
                else:
                    feats = block(pts[s], pts[s], feats, nbr[s])
            skips.append(feats)
        coarse = feats
        for s in reversed(range(len(self.decoders))):
            up = upsample(feats, pyramid.upsampling[s], pyramid.upsampling_weights[s])
            feats = self.decoders[s](torch.cat([up, skips[s]], 1))
        return coarse, self.out_proj(feats)
