"""Raw RGB-D frames as converters read them, before they become I2P samples."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class RGBDFrame:
    """One raw frame of a sequence, already in the colour camera's pixel grid.

    `depth_m` is registered to `image` (metres, 0 = missing) or None; `K` is the colour camera's
    intrinsics for `image`; `T_world_cam` maps camera points to the world (camera-to-world).
    `files` lists the raw files read, for the sample's `source`.
    """

    sequence: str
    frame: int
    image: np.ndarray
    depth_m: np.ndarray | None
    K: np.ndarray
    T_world_cam: np.ndarray
    files: dict[str, str] = field(default_factory=dict)
    timestamp: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
