"""The edge term of Hg-I2P's loss (Eq. 11): lambda1 * ||E^[mask] - E_I2P[mask]||^2 (a sum over the
entries, as the squared norm), E^ the predicted IoU before the row normalisation.

`edge_loss = "masked"` (the default): every entry inside the prior mask, the masked non-edges (GT IoU 0)
included, so E^ learns to be low where there is no edge and pairs of one row are ranked apart;
`"paper"`: only the GT's non-zero entries inside the prior mask (Eq. 11's mask; outside the prior mask
E^ is 0 by construction and carries no gradient), which never asks E^ to be low anywhere.
"""

from __future__ import annotations

from torch import Tensor


def edge_loss(predicted: Tensor, target: Tensor, prior_mask: Tensor, entries: str) -> Tensor:
    """The squared error of `predicted` (M, N) against `target` (GT IoU) over the `entries` chosen
    ("masked" or "paper", module docstring)."""
    chosen = prior_mask > 0
    if entries == "paper":
        chosen = chosen & (target > 0)
    return (predicted - target)[chosen].square().sum()
