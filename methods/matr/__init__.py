"""`matr`: a 2D3D-MATR-style learned image-to-point-cloud matcher (Li et al., ICCV 2023), in plain torch.

Pieces, one module each: `config` (MatrConfig, presets, fidelity, training key), `layers` (the
fidelity's layer conventions), `backbone2d` (ResNet or
EfficientNet-Lite0 encoder with a U-Net decoder; `efficientnet` holds the latter and its ImageNet
weights), `kpconv` and `backbone3d` (rigid KPConv encoder-decoder), `pointcloud` (voxel pyramid,
neighbours, node partition), `patches` (image patch pyramid), `positional` and `transformer` (the
cross-modal transformer), `gt_matches` and `losses` (MATR's GT rule and circle losses), `matching`
(coarse and fine mutual top-k), `data` (per-pair pipeline, Dataset, collate), `model`, `train`,
`checkpoint`, `official` (the official checkpoint's layout and name map), `inference` and `method`
(the i2pbench adapter `Matr`).
"""

from .config import MatrConfig, training_key_fields
from .method import Matr

__all__ = ["Matr", "MatrConfig", "training_key_fields"]
