"""MP-mining: heterogeneous edges E^_I2P learnt from multi-path adjacency maps (Sec. 4.2, Eq. 4).

Path maps, each (M, N): E1 = A E~, E2 = E~ B, E3 = A E~ B with A = E_I2I and B = E_P2P L1-normalised
by row and by column (so every map is a weighted mean of E~'s entries, in [0, 1] whatever M and N; the
demo normalises the same way), E0 = E~ itself; the `d` twins use the distance affinities. Each pair
(i, j) becomes a token: Linear(K -> dim) of its K path values (the per-pair reading of W^F in
R^{3MN x MN}, as the demo codes it); one multi-head attention layer over the tokens (residual and
LayerNorm); Linear(dim -> 1) and a sigmoid give E^ in (0, 1), the predicted IoU (starting near
`EDGE_PRIOR`), multiplied by the prior mask; `normalise_rows` gives the row-wise L1-normalised E^ the rest of the model uses.

Attention over the M*N tokens, `attention`:
- "full": every token attends to every token (the paper and the demo), `scaled_dot_product_attention`
  with the queries chunked so that at most `budget` scores exist at once (exact);
- "axial" (the default): along each row (the N tokens of a 2D region) and then along each column (the
  M tokens of a 3D region), keys restricted to the pairs inside the prior mask (a row or column without
  one attends to all), M*N*(M+N) scores instead of (M*N)^2. Each token then holds its own path values
  and those of its row's and its column's candidates: the pairs of one 2D region can be ranked against
  each other, which the full attention without row / column identity cannot do (every token gets the
  same context).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from .attention import MultiHeadAttention
from .graph import Affinities

EPS = 1e-8
# E^ starts near this IoU (the head's bias), about the mean GT IoU of an edge (0.15 and 0.16 in the
# synthetic rooms' slic segments): from 0.5, Adam would spend a thousand steps moving the bias alone.
EDGE_PRIOR = 0.1


def normalise_rows(x: Tensor) -> Tensor:
    """Rows divided by their sum (all-zero rows stay zero)."""
    return x / x.sum(-1, keepdim=True).clamp(min=EPS)


def path_maps(graph: Affinities, paths: Sequence[str]) -> Tensor:
    """(K, M, N) the maps named in `paths` (module docstring)."""
    maps = []
    for name in paths:
        a, b, e = (graph.i2i_pos, graph.p2p_pos, graph.i2p_pos) if name.endswith("d") else (graph.i2i, graph.p2p, graph.i2p)
        a, b = normalise_rows(a), normalise_rows(b.t()).t()  # A by rows, B by columns
        if name.startswith("E1"):
            e = a @ e
        elif name.startswith("E2"):
            e = e @ b
        elif name.startswith("E3"):
            e = a @ e @ b
        maps.append(e)
    return torch.stack(maps)


def candidates(mask: Tensor) -> Tensor:
    """(R, S) bool: the keys each row of the axial attention reads, its pairs inside the prior mask (all
    of them for a row without any)."""
    inside = mask > 0
    return inside | ~inside.any(1, keepdim=True)


class MPMining(nn.Module):
    """Path maps -> pair tokens -> attention -> E^ (module docstring)."""

    def __init__(self, paths: Sequence[str], dim: int, heads: int, attention: str, budget: int):
        super().__init__()
        self.paths, self.attention = tuple(paths), attention
        self.embed = nn.Linear(len(self.paths), dim)
        self.layers = nn.ModuleList(MultiHeadAttention(dim, heads, budget) for _ in range(1 if attention == "full" else 2))
        self.norms = nn.ModuleList(nn.LayerNorm(dim) for _ in self.layers)
        self.head = nn.Linear(dim, 1)
        nn.init.constant_(self.head.bias, math.log(EDGE_PRIOR / (1 - EDGE_PRIOR)))

    def forward(self, graph: Affinities, mask: Tensor) -> Tensor:
        """(M, N) E^ in [0, 1], zero outside the prior mask (before the row normalisation)."""
        m, n = mask.shape
        tokens = self.embed(path_maps(graph, self.paths).permute(1, 2, 0))  # (M, N, dim)
        if m and n:
            if self.attention == "full":
                flat = tokens.reshape(1, m * n, -1)
                tokens = self.norms[0](flat + self.layers[0](flat, flat)).reshape(m, n, -1)
            else:
                rows, cols = candidates(mask), candidates(mask.t())
                tokens = self.norms[0](tokens + self.layers[0](tokens, tokens, rows))  # along rows: batch M, length N
                across = tokens.transpose(0, 1)
                tokens = self.norms[1](across + self.layers[1](across, across, cols)).transpose(0, 1)  # along columns
        return torch.sigmoid(self.head(tokens)[..., 0]) * mask
