"""Shared machinery of the dataset converters (`i2pbench prepare`): the converter interface and
registry (`base`), run configuration (`config`), raw-file readers (`rawio`), depth registration
(`registration`), pairing of images with clouds (`pairing`), cloud building (`cloud`), the segmenter
hook (`hooks`) and the pipeline that writes datasets (`pipeline.prepare`, imported from there so that
this package stays light to import)."""

from .base import (
    BAD_INPUT,
    ConversionError,
    Converter,
    FrameError,
    FrameRef,
    FrameSkip,
    available_converters,
    get_converter,
    register,
)
from ..config import ConfigError
from .config import PrepareConfig

__all__ = [
    "BAD_INPUT",
    "ConfigError",
    "ConversionError",
    "Converter",
    "FrameError",
    "FrameRef",
    "FrameSkip",
    "PrepareConfig",
    "available_converters",
    "get_converter",
    "register",
]
