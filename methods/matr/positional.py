"""Fourier positional encodings of patch centres (2D) and node positions (3D), as MATR's: the
coordinates themselves, then sin(2^i x) and cos(2^i x) for i < frequencies, projected to the model width.
The order of the features: by sine/cosine, then dimension, then frequency (project), or vision3d's
(official: per frequency, the sines of every dimension, then their cosines). A permutation of the
same features: it only matters to the projection's weights."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def fourier_features(x: Tensor, frequencies: int, grouped: bool = False) -> Tensor:
    """(..., D) -> (..., D * (1 + 2 * frequencies)): [x, sin(2^i x)..., cos(2^i x)...] (module docstring)."""
    scales = 2.0 ** torch.arange(frequencies, device=x.device, dtype=x.dtype)
    if grouped:  # (..., F, D) angles: [sin(2^0 x), cos(2^0 x), sin(2^1 x), ...]
        angles = scales[:, None] * x[..., None, :]
        return torch.cat([x, torch.cat([torch.sin(angles), torch.cos(angles)], -1).flatten(-2)], -1)
    angles = (x[..., None] * scales).flatten(-2)  # (..., D * F)
    return torch.cat([x, torch.sin(angles), torch.cos(angles)], -1)


class FourierEncoding(nn.Module):
    """Fourier features of D-dimensional positions, linearly projected to `dim` channels."""

    def __init__(self, in_dims: int, dim: int, frequencies: int, grouped: bool = False):
        super().__init__()
        self.frequencies, self.grouped = frequencies, grouped
        self.proj = nn.Linear(in_dims * (1 + 2 * frequencies), dim)

    def forward(self, positions: Tensor) -> Tensor:
        return self.proj(fourier_features(positions, self.frequencies, self.grouped))
