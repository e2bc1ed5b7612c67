"""The Hg-I2P model: MATR's (`MatrModel`: backbones, cross-modal transformer, coarse-to-fine matching)
with the heterogeneous graph between coarse and fine matching.

The graph works on MATR's L2-normalised fine features: vertex features pooled over the regions
(`graph.py`), MP-mining (`mp_mining.py`) predicts E^, HE-adapting (`he_adapting.py`) refines the fine
pixel and point features along the row-normalised E^, and MATR's fine matching (and, in training,
its fine loss) runs on the refined, re-normalised features. The fine loss reads only the GT matches
whose pixel HE-adapting refined (`he_pixels`), the pixels fine matching reads at inference, so training
and inference compare the same refined features. Coarse matching is MATR's, unchanged. At
inference this is the `refine_fine` hook of `MatrModel.match`, timed as `mp_mining` (region pooling,
affinities, MP-mining) and `he_adapting`; the raw E^ (the predicted IoU) comes back in
`Matches.extras["edges"]`. The state dict holds MATR's keys unchanged, so a trained `matr` model can
start an `hgi2p` training.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import Tensor

from i2pbench.methods.matr.model import Features, MatrModel, StageClock

from .config import HgI2PConfig
from .data import HgBatch
from .graph import affinities, vertex_features
from .he_adapting import HEAdapting
from .losses import edge_loss
from .mp_mining import MPMining, normalise_rows


@dataclass
class HgFeatures(Features):
    """MATR's features (pixels and points refined by HE-adapting) and E^ (M, N) before normalisation."""

    edges: Tensor


def refined_pixels(config: HgI2PConfig) -> Tensor:
    """(H*W,) bool: the model-input pixels HE-adapting refines (`he_pixels`)."""
    v, u = torch.meshgrid(torch.arange(config.image_height), torch.arange(config.image_width), indexing="ij")
    if config.he_pixels == "all":
        return torch.ones(v.numel(), dtype=torch.bool)
    return ((v % config.patch_stride == 0) & (u % config.patch_stride == 0)).reshape(-1)


class HgI2PModel(MatrModel):
    """MATR plus MP-mining and HE-adapting (module docstring)."""

    config: HgI2PConfig

    def __init__(self, config: HgI2PConfig):
        super().__init__(config)
        self.mp_mining = MPMining(config.mp_paths, config.mp_dim, config.mp_heads, config.mp_attention, config.attention_chunk)
        self.he_adapting = HEAdapting(config.fine_dim, config.beta, config.attention_chunk)
        self.register_buffer("he_pixel_ok", refined_pixels(config), persistent=False)

    def mine_edges(self, pixels: Tensor, points: Tensor, batch: HgBatch) -> tuple[Tensor, Tensor, Tensor]:
        """(2D vertex features (M, C), 3D vertex features (N, C), E^ (M, N) before normalisation)."""
        cfg = self.config
        n2, n3 = batch.prior_mask.shape
        v2d = vertex_features(pixels, batch.pixel_region, batch.centre_pixels, n2, cfg.region_feature)
        v3d = vertex_features(points, batch.point_region, batch.centre_points, n3, cfg.region_feature)
        positions = any(p.endswith("d") for p in cfg.mp_paths)
        graph = affinities(v2d, v3d, batch.centres_2d, batch.projected_3d, batch.prior_mask, cfg.alpha, cfg.alpha_pos, positions)
        return v2d, v3d, self.mp_mining(graph, batch.prior_mask)

    def adapt(self, pixels: Tensor, points: Tensor, v2d: Tensor, v3d: Tensor, edges: Tensor, batch: HgBatch) -> tuple[Tensor, Tensor]:
        """HE-adapting along the row-normalised `edges`, re-normalised (nothing changes at beta = 0)."""
        if self.config.beta == 0:
            return pixels, points
        pixel_region = batch.pixel_region.masked_fill(~self.he_pixel_ok, -1)
        pixels, points = self.he_adapting(pixels, pixel_region, points, batch.point_region, v2d, v3d, edges)
        return F.normalize(pixels, dim=1), F.normalize(points, dim=1)

    def forward(self, batch: HgBatch) -> HgFeatures:
        f = super().forward(batch)
        v2d, v3d, raw = self.mine_edges(f.pixels, f.points, batch)
        pixels, points = self.adapt(f.pixels, f.points, v2d, v3d, normalise_rows(raw), batch)
        return HgFeatures(f.patches, f.nodes, pixels, points, raw)

    def correspondence_losses(self, f: Features, batch: HgBatch) -> tuple[Tensor, Tensor]:
        """MATR's (coarse, fine) circle losses, the fine one on the GT matches whose pixel is refined."""
        refined = self.he_pixel_ok[batch.fine_pixels]
        if refined.all():
            return super().correspondence_losses(f, batch)
        rows = torch.nonzero(refined).squeeze(1)
        fine = {"fine_pixels": batch.fine_pixels[rows], "fine_points": batch.fine_points[rows]}
        fine |= {k: getattr(batch, k)[rows][:, rows] for k in ("fine_dist_3d", "fine_dist_2d")}
        return super().correspondence_losses(f, replace(batch, **fine))

    def losses(self, batch: HgBatch) -> dict[str, Tensor]:
        """MATR's circle losses (`corr` = coarse + fine) on the refined features, the edge term, and
        `loss` = corr + lambda1 * edge."""
        f = self(batch)
        coarse, fine = self.correspondence_losses(f, batch)
        edge = edge_loss(f.edges, batch.edge_target, batch.prior_mask, self.config.edge_loss)
        corr = coarse + fine
        return {"loss": corr + self.config.lambda1 * edge, "corr": corr, "coarse": coarse, "fine": fine, "edge": edge}

    def refine_fine(self, pixels: Tensor, points: Tensor, batch: HgBatch, clock: StageClock) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        with clock("mp_mining"):
            v2d, v3d, raw = self.mine_edges(pixels, points, batch)
        with clock("he_adapting"):
            pixels, points = self.adapt(pixels, points, v2d, v3d, normalise_rows(raw), batch)
        return pixels, points, {"edges": raw}

