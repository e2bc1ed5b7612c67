"""`HgI2PConfig`: MATR's flat config (`MatrConfig`, with its presets and training key) plus the graph's fields.

Presets work as MATR's: every preset-controlled field defaults to None and is filled from the preset,
an explicit value always wins. `HG_PRESETS` holds what Hg-I2P's presets change on top of MATR's (the
paper trains 30 epochs, Appendix B); then MATR's presets fill the rest.

Fields marked inference-only (MATR's matching thresholds, and here the segmenter, HC-pruning and the
edge threshold) only change `predict`: rows that differ only in them share one trained model
(`training_key_fields`). Pixel quantities (tau_2d, alpha_pos, delta_rej, the PnP threshold) are in
pixels of the stored image, as the correspondences are (640x480 in the paper's data).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Literal

from i2pbench.methods.matr.config import INFERENCE_ONLY, MatrConfig
from i2pbench.segment import SEGMENTERS

# Multi-path maps MP-mining can take as pair features: the paper's E1 = E_I2I E~, E2 = E~ E_P2P,
# E3 = E_I2I E~ E_P2P on feature affinities; the demo's distance-based twins (d: affinities of pixel
# distances between segment centres, 3D centres projected with the prior) and the direct maps E0 = E~
# (feature) and E0d (distance).
PATHS = ("E1", "E2", "E3", "E1d", "E2d", "E3d", "E0", "E0d")

HG_PRESETS: dict[str, dict[str, Any]] = {"paper": {"epochs": 30}, "tiny": {}, "small": {}}


def _inference(default: Any) -> Any:
    return field(default=default, metadata={INFERENCE_ONLY: True})


@dataclass(frozen=True)
class HgI2PConfig(MatrConfig):
    """Settings of the `hgi2p` method: every `MatrConfig` field, then the graph's (module docstring)."""

    # regions and the initial graph
    region_feature: Literal["mean", "centre"] = "mean"  # vertex features: mean over the segment (paper) or the demo's centre sample
    max_regions: int = 128  # most 2D and most 3D segments per pair (the largest kept; the rest count as no segment)
    alpha: float = 1.6  # E = exp(-alpha d^2) on L2-normalised vertex features
    alpha_pos: float = 0.016  # 1/px^2: the distance-based affinities of the demo's paths (E*d)
    tau_2d: float = 16.0  # px: prior mask radius around a 2D segment centre for projected 3D centres
    prior_noise_deg: float = 0.0  # expected prior noise: the mask radius grows by the pixel shift it can cause
    prior_noise_m: float = 0.0  # (f*theta + f*t/z); with cloud_frame "stored" also the training priors' noise
    # MP-mining
    mp_paths: tuple[str, ...] = ("E1", "E2", "E3")  # the pair features (PATHS), in order
    mp_dim: int = 32  # pair token size
    mp_heads: int = 4
    mp_attention: Literal["full", "axial"] = "axial"  # along each row then each column (pairs of a row / column compete), or over all M*N pair tokens
    attention_chunk: int = 1 << 22  # most attention scores computed at once (queries are chunked to fit)
    # HE-adapting
    beta: float = 0.1  # G = (1 - beta) F + beta * attention
    he_pixels: Literal["matched", "all"] = "matched"  # pixels refined: those fine matching reads (every patch_stride-th), or all
    # loss
    lambda1: float = 0.064
    edge_loss: Literal["masked", "paper"] = "masked"  # entries of the edge loss: every pair inside the prior mask, non-edges included, or the GT edges only (paper)
    # inference only: the query image's segmentation, the predicted edges, HC-pruning
    segmenter: str = _inference("slic")  # 2D segmenter run on the test image at predict time ("" = use the view's seg2d)
    segmenter_downscale: int = _inference(0)  # its working resolution's divisor (slic, felzenszwalb; 0 = the segmenter's default, 2: the data's own labels)
    edge_threshold: float = _inference(0.1)  # predicted edge: raw E^ (the predicted IoU) at least this (also HC-pruning's links)
    pruning: bool = _inference(True)  # HC-pruning at all (False = the paper's dagger row)
    criterion_1: bool = _inference(True)  # inside an edge-linked region pair and reprojection <= delta_rej
    criterion_2: bool = _inference(True)  # graph-consistency score passes tau_rej
    delta_rej: float = _inference(15.0)  # px
    tau_rej: Literal["top-k", "fixed"] = _inference("top-k")
    tau_rej_keep: float = _inference(0.85)  # top-k: the share of correspondences kept by criterion II
    tau_rej_fixed: float = _inference(0.98)  # fixed: the cosine threshold of criterion II
    pnp_solver: Literal["usac", "p3p"] = _inference("usac")  # region pose: OpenCV's USAC (MAGSAC++) or P3P RANSAC (the demo's, slower)
    pnp_iterations: int = _inference(1000)  # PnP-RANSAC on region centres, 5 px (the demo: 5000); 1000 finds an all-inlier sample of 4 at 99.9 % down to 29 % inlier links
    pnp_reprojection_px: float = _inference(5.0)
    fallback_rotation_deg: float = _inference(20.0)  # a region pose farther from the prior is replaced by the prior
    fallback_translation_m: float = _inference(0.4)

    def __post_init__(self) -> None:
        for name, value in HG_PRESETS.get(self.preset, {}).items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        object.__setattr__(self, "mp_paths", tuple(self.mp_paths))
        super().__post_init__()

    def _check(self) -> None:
        super()._check()
        problems = []
        if not self.mp_paths or not set(self.mp_paths) <= set(PATHS) or len(set(self.mp_paths)) != len(self.mp_paths):
            problems.append(f"mp_paths must be distinct names among {PATHS}, got {self.mp_paths}")
        if min(self.max_regions, self.mp_dim, self.mp_heads, self.attention_chunk, self.pnp_iterations) < 1 or self.mp_dim % self.mp_heads:
            problems.append("max_regions, mp_dim, mp_heads, attention_chunk and pnp_iterations must be >= 1, mp_dim divisible by mp_heads")
        if min(self.alpha, self.alpha_pos, self.tau_2d, self.delta_rej, self.pnp_reprojection_px) <= 0:
            problems.append("alpha, alpha_pos, tau_2d, delta_rej and pnp_reprojection_px must be positive")
        if min(self.prior_noise_deg, self.prior_noise_m, self.lambda1, self.fallback_rotation_deg, self.fallback_translation_m) < 0:
            problems.append("prior noise, lambda1 and the fallback distances must be >= 0")
        if self.segmenter and self.segmenter not in SEGMENTERS.names():
            problems.append(f"segmenter must be '' or one of {SEGMENTERS.names()}, got {self.segmenter!r}")
        elif self.segmenter_downscale and (self.segmenter_downscale < 0 or "downscale" not in {f.name for f in fields(SEGMENTERS.get(self.segmenter).Config)}):
            problems.append(f"segmenter_downscale needs a segmenter with a `downscale` option and must be >= 0, got {self.segmenter!r}, {self.segmenter_downscale}")
        if not 0 <= self.beta <= 1 or not 0 < self.tau_rej_keep <= 1 or not -1 <= self.tau_rej_fixed <= 1 or not 0 <= self.edge_threshold <= 1:
            problems.append("beta and edge_threshold must lie in [0, 1], tau_rej_keep in (0, 1], tau_rej_fixed in [-1, 1]")
        if problems:
            raise ValueError("invalid hgi2p config: " + "; ".join(problems))
