"""How the backbones' layers are built under each fidelity (`MatrConfig.fidelity`): the LeakyReLU
slope, the GroupNorm group count and whether a convolution or linear layer before a norm has a bias.

project: slope 0.1, gcd(channels, norm_groups) groups, no bias before a norm.
official (vision3d's layer builders): slope 0.2, the most groups <= norm_groups (halving from it) that
leave at least 8 channels a group (1 group where none does; vision3d refuses those widths), and a bias
on every convolution, KPConv and linear layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from torch import nn

from .config import MatrConfig

MIN_GROUP_CHANNELS = 8  # vision3d: at least this many channels per GroupNorm group


@dataclass(frozen=True)
class LayerStyle:
    """The layer conventions of one fidelity (module docstring); KPConv also takes its neighbour count
    rule and whether its kernel points are saved from `official`."""

    official: bool
    max_groups: int

    @classmethod
    def of(cls, config: MatrConfig) -> LayerStyle:
        return cls(config.fidelity == "official", config.norm_groups)

    @property
    def slope(self) -> float:
        return 0.2 if self.official else 0.1

    @property
    def bias(self) -> bool:
        """Whether a convolution or linear layer followed by a norm has a bias."""
        return self.official

    def groups(self, channels: int) -> int:
        """GroupNorm groups for `channels` channels."""
        if not self.official:
            return math.gcd(channels, self.max_groups)
        groups = self.max_groups
        while groups > 1 and (channels % groups or channels // groups < MIN_GROUP_CHANNELS):
            groups //= 2
        return max(groups, 1)

    def norm(self, channels: int) -> nn.GroupNorm:
        return nn.GroupNorm(self.groups(channels), channels)

    def act(self) -> nn.LeakyReLU:
        return nn.LeakyReLU(self.slope)
