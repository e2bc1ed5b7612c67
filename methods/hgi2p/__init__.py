"""`hgi2p`: Hg-I2P (An et al., CVPR 2026), heterogeneous-graph image-to-point-cloud registration on top
of `matr`, in plain torch.

Pieces, one module each: `config` (HgI2PConfig: MatrConfig plus the graph's fields), `regions` (the
segments of a pair, their centres, the prior mask, the GT edge matrix), `data` (MATR's pairs with
regions, collate, the training Dataset), `graph` (vertex features, affinities), `attention` (chunked
scaled-dot-product attention), `mp_mining`, `he_adapting`, `losses` (the edge term), `model`
(HgI2PModel, a MatrModel), `pruning` (HC-pruning), `edges` (predicted edges, edge precision),
`inference` and `method` (the i2pbench adapter `HgI2P`).
"""

from .config import HgI2PConfig
from .method import HgI2P

__all__ = ["HgI2P", "HgI2PConfig"]
