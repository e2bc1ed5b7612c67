"""The image backbone: an encoder (MATR's ResNet, or EfficientNet-Lite0) and a U-Net/FPN decoder that
gives the 1/8 coarse map and the full-resolution fine map, plus the post-transformer patch pyramid.

ResNet (MATR's): a 7x7 stride-2 stem, two basic blocks at 1/2 (b channels), two at 1/4 (2b), two at
1/8 (4b); GroupNorm and LeakyReLU. Decoder: per stride from the deepest, a 1x1 lateral of the encoder
map plus the upsampled coarser result, refined by two 3x3 convolutions to that stride's width; the
1/8 result is the coarse map (4b channels), the 1/2 result (official fidelity: plus a 1x1 of the stem,
MATR's `decoder1_1`) is upsampled to full resolution and refined into the fine map. Layer conventions
(slope, groups, biases) follow `LayerStyle`.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from .config import MatrConfig
from .efficientnet import EfficientNetLite0Encoder, load_imagenet_weights
from .layers import LayerStyle


def conv_norm_act(cin: int, cout: int, kernel: int, style: LayerStyle, stride: int = 1, act: bool = True) -> nn.Sequential:
    """Conv -> GroupNorm -> LeakyReLU (no activation with act=False)."""
    layers = [nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=style.bias), style.norm(cout)]
    return nn.Sequential(*layers, style.act() if act else nn.Identity())


class BasicBlock(nn.Module):
    """ResNet basic block; a strided 3x3 convolution on the shortcut when it downsamples."""

    def __init__(self, cin: int, cout: int, style: LayerStyle, stride: int = 1):
        super().__init__()
        self.conv1 = conv_norm_act(cin, cout, 3, style, stride)
        self.conv2 = conv_norm_act(cout, cout, 3, style, act=False)
        self.shortcut = conv_norm_act(cin, cout, 3, style, stride, act=False) if stride != 1 or cin != cout else nn.Identity()
        self.act = style.act()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.conv2(self.conv1(x)) + self.shortcut(x))


class ResNetEncoder(nn.Module):
    """MATR's image encoder; `forward` gives {stride: map} at strides 2, 4, 8 (b, 2b, 4b channels) and
    the stem's 1/2 map under "stem"."""

    def __init__(self, in_channels: int, base: int, style: LayerStyle):
        super().__init__()
        self.stem = conv_norm_act(in_channels, base, 7, style, stride=2)
        self.stages = nn.ModuleList()
        cin = base
        for cout, stride in ((base, 1), (2 * base, 2), (4 * base, 2)):
            self.stages.append(nn.Sequential(BasicBlock(cin, cout, style, stride), BasicBlock(cout, cout, style)))
            cin = cout
        self.channels = {2: base, 4: 2 * base, 8: 4 * base}

    def forward(self, x: Tensor) -> dict[int | str, Tensor]:
        x = self.stem(x)
        out: dict[int | str, Tensor] = {"stem": x}
        for stage, stride in zip(self.stages, (2, 4, 8)):
            x = stage(x)
            out[stride] = x
        return out


class DecoderLevel(nn.Module):
    """One decoder stride: lateral 1x1 of the encoder map (+ the upsampled coarser result), then two
    3x3 convolutions to `cout` (or none, for the deepest level of an encoder that ends at 1/8)."""

    def __init__(self, cin: int, width: int, cout: int, style: LayerStyle, refine: bool):
        super().__init__()
        self.lateral = nn.Conv2d(cin, width, 1)
        self.refine = nn.Sequential(conv_norm_act(width, width, 3, style), nn.Conv2d(width, cout, 3, padding=1)) if refine else nn.Identity()

    def forward(self, feat: Tensor, coarser: Tensor | None) -> Tensor:
        x = self.lateral(feat)
        if coarser is not None:
            x = x + F.interpolate(coarser, size=x.shape[-2:], mode="bilinear", align_corners=True)
        return self.refine(x)


class ImageBackbone(nn.Module):
    """Encoder + decoder: `forward(image)` gives the (1, coarse_dim, H/8, W/8) coarse map and the
    (1, fine_dim, H, W) fine map; `coarse_dim` is 4 * image_base_channels."""

    def __init__(self, config: MatrConfig, in_channels: int):
        super().__init__()
        b, style = config.image_base_channels, LayerStyle.of(config)
        if config.image_encoder == "efficientnet-lite0":
            self.encoder = EfficientNetLite0Encoder()
            if config.image_pretrained:
                load_imagenet_weights(self.encoder)
        else:
            self.encoder = ResNetEncoder(in_channels, b, style)
        self.coarse_dim = 4 * b
        widths = {16: 4 * b, 8: 4 * b, 4: 2 * b, 2: b}  # output width of each decoder stride
        strides = sorted(self.encoder.channels, reverse=True)  # deepest first
        self.strides = strides
        levels = {}
        for i, s in enumerate(strides):
            width = widths[strides[i - 1]] if i else widths[s]  # lateral width = the coarser result's
            levels[str(s)] = DecoderLevel(self.encoder.channels[s], width, widths[s], style, refine=i > 0 or s != 8)
        self.levels = nn.ModuleDict(levels)
        # official: the stem's 1/2 map joins the 1/2 result through a 1x1 convolution (MATR's decoder1_1)
        self.stem_skip = nn.Conv2d(b, b, 1) if config.fidelity == "official" and isinstance(self.encoder, ResNetEncoder) else None
        self.full = nn.Sequential(conv_norm_act(b, b, 3, style), nn.Conv2d(b, b, 3, padding=1))
        self.out_proj = nn.Conv2d(b, config.fine_dim, 1)

    def forward(self, image: Tensor) -> tuple[Tensor, Tensor]:
        feats = self.encoder(image)
        x, coarse = None, None
        for s in self.strides:
            x = self.levels[str(s)](feats[s], x)
            if s == 8:
                coarse = x
        if self.stem_skip is not None:
            x = x + self.stem_skip(feats["stem"])
        x = F.interpolate(x, size=image.shape[-2:], mode="bilinear", align_corners=True)
        return coarse, self.out_proj(self.full(x))


class PatchPyramid(nn.Module):
    """After the transformer: the coarse patch map and `levels - 1` stride-2 basic-block downsamplings,
    each through a 1x1 latent; gives one (1, C, h, w) map per patch level (MATR's FeaturePyramid)."""

    def __init__(self, dim: int, levels: int, style: LayerStyle):
        super().__init__()
        self.down = nn.ModuleList(BasicBlock(dim, dim, style, stride=2) for _ in range(levels - 1))
        self.latent = nn.ModuleList(nn.Conv2d(dim, dim, 1) for _ in range(levels))

    def forward(self, x: Tensor) -> list[Tensor]:
        maps = [x]
        for down in self.down:
            maps.append(down(maps[-1]))
        return [latent(m) for latent, m in zip(self.latent, maps)]
