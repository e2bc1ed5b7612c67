"""The registry of every plug-in kind, and where each kind's built-ins go:

| kind | base class | built-ins (installed from) | entry-point group |
|---|---|---|---|
| methods | `i2pbench.method.Method` | `methods/` (`i2pbench.methods`) | `i2pbench.methods` |
| dataset converters | `i2pbench.convert.base.Converter` | `datasets/` (`i2pbench.datasets`) | `i2pbench.datasets` |
| synthetic raw layouts | `i2pbench.synth.layout.SynthLayout` | `datasets/` (`i2pbench.datasets`) | `i2pbench.synth_layouts` |
| 2D segmenters | `i2pbench.segment.base.Segmenter` | `i2pbench/segment/segmenters/` | `i2pbench.segmenters` |

Each base class is named by its path and imported on first use, so this module is light: the CLI lists
plug-ins (`Registry.listing`) without importing numpy or a converter.
"""

from __future__ import annotations

from .registry import Registry

# Each registry holds the subclasses of the base class its path names (not imported here: the base
# modules import this one).
METHODS = Registry("method", "i2pbench.method:Method", "i2pbench.methods", "i2pbench.methods")
CONVERTERS = Registry("dataset", "i2pbench.convert.base:Converter", "i2pbench.datasets", "i2pbench.datasets")
LAYOUTS = Registry("synthetic layout", "i2pbench.synth.layout:SynthLayout", "i2pbench.datasets", "i2pbench.synth_layouts")
SEGMENTERS = Registry("segmenter", "i2pbench.segment.base:Segmenter", "i2pbench.segment.segmenters", "i2pbench.segmenters")
