"""Shared machinery of the dataset converters (`i2pbench prepare`): the converter interface and
registry (`base`), the frame records (`records`), run configuration (`config`), raw-file readers (`rawio`), depth registration
(`registration`), pairing of images with clouds (`pairing`), cloud building (`cloud`), the segmenter
hook (`hooks`) and the pipeline that writes datasets (`pipeline.prepare`, imported from there so that
this package stays light to import)."""

from ..errors import ConfigError, ConversionError
from .base import CONVERTERS, Converter
from .config import PrepareConfig
from .records import BAD_INPUT, FrameError, FrameRef, FrameSkip

__all__ = [
    "BAD_INPUT",
    "CONVERTERS",
    "ConfigError",
    "ConversionError",
    "Converter",
    "FrameError",
    "FrameRef",
    "FrameSkip",
    "PrepareConfig",
]
