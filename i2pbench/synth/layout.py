"""The synthetic raw layout plug-in: a dataset's writer of procedural scenes in its native file layout.

A layout is a `SynthLayout` subclass with `name` = the dataset's converter name, living in the dataset's
own package (`datasets/<dataset>/synth.py`); `LAYOUTS` finds them (see `i2pbench.registry`).
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..plugins import LAYOUTS  # noqa: F401 (re-exported; every registry is defined in `plugins`)
from .config import SynthConfig


class SynthLayout:
    """Writes synthetic scenes as the named dataset's raw files, so its real converter runs on them."""

    name: ClassVar[str] = ""
    seed_code: ClassVar[int | None] = None  # mixed into every scene's seed; None = a hash of the name

    def write_scene(self, rawdir: Path, index: int, frames: int, rng: np.random.Generator, config: SynthConfig) -> dict:
        """Render scene `index` (`frames` frames a sequence) under `rawdir`; returns its synth.json record."""
        raise NotImplementedError

    @classmethod
    def scene_rng(cls, seed: int, index: int) -> np.random.Generator:
        """The generator of scene `index`: seeded by (seed, index, the layout's `seed_code`), so a scene does
        not depend on which other scenes or layouts are rendered. The built-in layouts keep the codes
        0-4 they were made with (the synthetic data stays byte-identical); others use a hash of the name."""
        code = zlib.crc32(cls.name.encode()) if cls.seed_code is None else cls.seed_code
        return np.random.default_rng([seed, index, code])
