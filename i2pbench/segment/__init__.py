"""2D segments, SAM3D-style fused 3D segments and GT heterogeneous edges of I2P samples.

- `make_segmenter(name, options)`: 2D segmenters by name (`felzenszwalb`, `slic`, `sam`, `mobile_sam`,
  `masks`, `oracle`; see `SEGMENTERS`).
- `make_annotator(name, options)`: the callable `prepare --segmenter NAME` and `i2pbench segment` use to
  fill a sample's `seg2d`, `seg3d` and `edges` from its contributing frames.
- `fuse_segments` (fusion.py), `compute_edges` (edges.py), drawing in visualize.py, statistics in stats.py.
"""

from . import classical, precomputed, sam  # noqa: F401  (register the segmenters)
from .annotate import Annotator, make_annotator
from .base import REGISTRY as SEGMENTERS
from .base import Segmenter, make_segmenter
from .edges import EdgeConfig, compute_edges, project_segments
from .fusion import FusionConfig, LabelledView, fuse_segments

__all__ = [
    "SEGMENTERS",
    "Annotator",
    "EdgeConfig",
    "FusionConfig",
    "LabelledView",
    "Segmenter",
    "compute_edges",
    "fuse_segments",
    "make_annotator",
    "make_segmenter",
    "project_segments",
]
