"""The MATR model: backbones -> cross-modal transformer on coarse patches and nodes -> patch pyramid;
training losses at both levels; inference matching with per-stage timings."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .backbone2d import ImageBackbone, PatchPyramid
from .backbone3d import PointBackbone, stage_channels
from .config import MatrConfig
from .data import MatrBatch, cached_patch_pyramid
from .layers import LayerStyle
from .losses import coarse_loss, fine_loss
from .matching import coarse_match, fine_match
from .patches import patch_positions
from .transformer import CrossModalTransformer


@dataclass
class Features:
    """L2-normalised features: coarse patches of all levels (P, D), coarse nodes (N_nodes, D), fine
    pixels (H*W, F), fine points (N, F)."""

    patches: Tensor
    nodes: Tensor
    pixels: Tensor
    points: Tensor


@dataclass
class Matches:
    """Pixel flat indices (into the model-input image), point indices (into the model's points) and
    cosine scores, best first; `extras` holds what a subclass's `refine_fine` hook made on the way
    (MATR: nothing)."""

    pixels: Tensor
    points: Tensor
    scores: Tensor
    extras: dict[str, Tensor] = field(default_factory=dict)


class StageClock:
    """Wall-clock seconds per named stage; CUDA work is synchronised at both ends of each stage."""

    def __init__(self, device: torch.device):
        self.device = device
        self.seconds: dict[str, float] = {}

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        self._sync()
        start = time.perf_counter()
        yield
        self._sync()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - start


class MatrModel(nn.Module):
    """2D3D-MATR in plain torch (see the package docstring for the pieces)."""

    def __init__(self, config: MatrConfig):
        super().__init__()
        self.config = config
        self.backbone2d = ImageBackbone(config, 3 if config.input_color else 1)
        self.backbone3d = PointBackbone(config, 4 if config.input_color else 1)
        d = config.transformer_dim
        self.transformer = CrossModalTransformer(
            self.backbone2d.coarse_dim, stage_channels(config)[-1], d, config.transformer_heads, config.transformer_blocks, config.fourier_frequencies,
            grouped_fourier=config.fidelity == "official",
        )  # fmt: skip
        self.patch_pyramid = PatchPyramid(d, config.patch_levels, LayerStyle.of(config))
        tables = cached_patch_pyramid(config.image_height, config.image_width, config.coarse_grid, config.patch_levels, config.patch_stride)
        for level, table in enumerate(tables):
            self.register_buffer(f"patch_table_{level}", torch.from_numpy(table), persistent=False)
        self.register_buffer("patch_xy", torch.from_numpy(patch_positions(config.coarse_grid, config.fidelity)), persistent=False)
        if config.fidelity == "official":  # calibrated on the training data: stored with the weights
            limits = config.neighbor_limits or (0,) * config.num_stages
            self.register_buffer("neighbor_limits", torch.tensor(limits, dtype=torch.long))

    def calibrated_config(self) -> MatrConfig:
        """The config with the neighbour limits this model's weights hold (official fidelity; the
        config as it is otherwise, or while the stored limits are unset)."""
        stored = tuple(int(n) for n in getattr(self, "neighbor_limits", ()))
        if not stored or min(stored) < 1:
            return self.config
        return dataclasses.replace(self.config, neighbor_limits=stored)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """nn.Module's, then the config takes the neighbour limits the weights hold (`calibrated_config`)."""
        result = super().load_state_dict(state_dict, strict, assign)
        self.config = self.calibrated_config()
        return result

    @property
    def patch_tables(self) -> list[Tensor]:
        return [getattr(self, f"patch_table_{level}") for level in range(self.config.patch_levels)]

    def backbones(self, batch: MatrBatch) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(1/8 image map, full-resolution image map, node features, fine point features), raw."""
        img_coarse, img_fine = self.backbone2d(batch.image)
        pcd_coarse, pcd_fine = self.backbone3d(batch.feats, batch.pyramid)
        return img_coarse, img_fine, pcd_coarse, pcd_fine

    def fuse(self, img_coarse: Tensor, pcd_coarse: Tensor, node_xyz: Tensor) -> tuple[Tensor, Tensor]:
        """Normalised coarse features of every patch of every level (P, D) and of the nodes (N, D)."""
        rows, cols = self.config.coarse_grid
        grid = F.interpolate(img_coarse, size=(rows, cols), mode="bilinear", align_corners=True)
        tokens = grid[0].flatten(1).t()  # (rows * cols, C), row-major like the patch tables
        img, pcd = self.transformer(tokens, self.patch_xy, pcd_coarse, node_xyz)
        maps = self.patch_pyramid(img.t().reshape(1, -1, rows, cols))
        patches = torch.cat([m[0].flatten(1).t() for m in maps])
        return F.normalize(patches, dim=1), F.normalize(pcd, dim=1)

    def forward(self, batch: MatrBatch) -> Features:
        img_coarse, img_fine, pcd_coarse, pcd_fine = self.backbones(batch)
        patches, nodes = self.fuse(img_coarse, pcd_coarse, batch.pyramid.points[-1])
        pixels = F.normalize(img_fine[0].flatten(1).t(), dim=1)
        return Features(patches, nodes, pixels, F.normalize(pcd_fine, dim=1))

    def losses(self, batch: MatrBatch) -> dict[str, Tensor]:
        """`coarse` and `fine` circle losses of a batch with ground truth, and their sum `loss`."""
        coarse, fine = self.correspondence_losses(self(batch), batch)
        return {"loss": coarse + fine, "coarse": coarse, "fine": fine}

    def correspondence_losses(self, f: Features, batch: MatrBatch) -> tuple[Tensor, Tensor]:
        """The (coarse, fine) circle losses of the features of a batch with ground truth."""
        coarse = coarse_loss(f.patches, f.nodes, batch.coarse_patches, batch.coarse_nodes, batch.coarse_min_overlap, batch.coarse_max_overlap, self.config)
        fine = fine_loss(f.pixels[batch.fine_pixels], f.points[batch.fine_points], batch.fine_dist_3d, batch.fine_dist_2d, self.config)
        return coarse, fine

    def refine_fine(self, pixels: Tensor, points: Tensor, batch: MatrBatch, clock: StageClock) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """Hook between coarse and fine matching at inference: the normalised fine pixel and point
        features fine matching will use, and anything else to hand back in `Matches.extras`. MATR
        leaves them as they are (a subclass times its own stages on `clock`)."""
        return pixels, points, {}

    @torch.no_grad()
    def match(self, batch: MatrBatch) -> tuple[Matches, dict[str, float]]:
        """Correspondences of one batch and the seconds of its stages (backbones, coarse_matching,
        fine_matching, and whatever `refine_fine` times)."""
        cfg = self.config
        clock = StageClock(batch.image.device)
        with clock("backbones"):
            img_coarse, img_fine, pcd_coarse, pcd_fine = self.backbones(batch)
        with clock("coarse_matching"):
            patch_feats, node_feats = self.fuse(img_coarse, pcd_coarse, batch.pyramid.points[-1])
            patches, nodes = coarse_match(patch_feats, node_feats, batch.node_valid, cfg.coarse_topk, cfg.coarse_threshold, cfg.coarse_min_pairs, batch.patch_valid)
        with clock("fine_matching"):
            pixels = F.normalize(img_fine[0].flatten(1).t(), dim=1)
            points = F.normalize(pcd_fine, dim=1)
        pixels, points, extras = self.refine_fine(pixels, points, batch, clock)
        with clock("fine_matching"):
            found = fine_match(pixels, points, self.patch_tables, batch.node_patches, patches, nodes, cfg.fine_topk, cfg.fine_threshold)
            if cfg.topk:
                found = tuple(x[: cfg.topk] for x in found)
        return Matches(*found, extras=extras), clock.seconds


def pixel_coordinates(flat: np.ndarray, config: MatrConfig, stored_size: tuple[int, int]) -> np.ndarray:
    """(N, 2) float32 (u, v) in the stored image's pixels of flat model-input pixel indices (pixel
    centres kept under the resize: u_stored = (u + 0.5) * W_stored / W_model - 0.5)."""
    u, v = flat % config.image_width, flat // config.image_width
    sx, sy = stored_size[0] / config.image_width, stored_size[1] / config.image_height
    return np.stack([(u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5], 1).astype(np.float32)

