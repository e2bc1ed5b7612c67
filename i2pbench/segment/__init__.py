"""2D segments, SAM3D-style fused 3D segments and GT heterogeneous edges of I2P samples.

- `make_segmenter(name, options)`: 2D segmenters by name (`felzenszwalb`, `slic`, `sam`, `mobile_sam`,
  `masks`, `oracle`, in `segmenters/`; see `SEGMENTERS`).
- `make_annotator(name, options)`: the callable `prepare --segmenter NAME` and `i2pbench segment` use to
  fill a sample's `seg2d`, `seg3d` and `edges` from its contributing frames.
- `fuse_segments` (fusion.py), `compute_edges` (edges.py), drawing in visualize.py, statistics in stats.py.
"""

from .annotate import Annotator, annotator_factory, make_annotator
from .base import SEGMENTERS, Segmenter, make_segmenter
from .edges import EdgeConfig, compute_edges, project_segments
from .fusion import FusionConfig, LabelledView, fuse_segments

__all__ = [
    "SEGMENTERS",
    "Annotator",
    "annotator_factory",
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
