"""The edge term of Hg-I2P's loss (Eq. 11): lambda1 * ||E^[mask] - E_I2P[mask]||^2 (a sum over the
entries, as the squared norm), E^ the predicted IoU before the row normalisation.

`on = "edges"` (the paper): the mask is the GT's non-zero entries, as far as the prior mask lets the
model predict them (outside it E^ is 0 by construction and the entry carries no gradient);
`on = "prior"`: every entry inside the prior mask, GT zeros included (the paper's mask never asks
E^ to be low where there is no edge)."""

from __future__ import annotations

from torch import Tensor


def edge_loss(predicted: Tensor, target: Tensor, prior_mask: Tensor, on: str) -> Tensor:
    """The squared error of `predicted` (M, N) against `target` (GT IoU) over the chosen entries."""
    chosen = prior_mask > 0
    if on == "edges":
        chosen = chosen & (target > 0)
    return (predicted - target)[chosen].square().sum()
