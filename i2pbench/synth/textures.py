"""Procedural solid textures: a colour evaluated at 3D surface points, per object.

Every texture blends two colours of one palette by a pattern (`checker`, `stripes`, `waves`,
`windows`, `road`) and adds a fine per-cell speckle so that surfaces carry local detail for
feature matching. Patterns are evaluated in world coordinates shifted by a per-texture offset, which
keeps cell boundaries off the axis-aligned faces (no flicker on a plane at z = 0).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

import numpy as np

PATTERNS = ("checker", "stripes", "waves", "windows", "road")


@dataclass(frozen=True)
class Texture:
    """A two-colour pattern; colours are RGB in [0, 1], `scale` the pattern period in metres."""

    pattern: str
    colors: tuple[tuple[float, float, float], tuple[float, float, float]]
    scale: float
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speckle: float = 0.08
    speckle_cell: float = 0.015
    detail_seed: int = 0
    wave_dirs: tuple[tuple[float, float, float], ...] = field(default=())
    road_half_width: float = 0.0

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise ValueError(f"unknown texture pattern {self.pattern!r}; known: {PATTERNS}")

    def mix(self, points: np.ndarray) -> np.ndarray:
        """Blend weight in [0, 1] of the second colour at each (N,3) world point."""
        p = (points + np.asarray(self.offset, points.dtype)) / points.dtype.type(self.scale)
        if self.pattern == "checker":
            return (np.floor(p).astype(np.int64).sum(axis=1) % 2).astype(np.float32)
        if self.pattern == "stripes":
            return (np.floor(_dot(p, self.direction)) % 2).astype(np.float32)
        if self.pattern == "waves":
            value = sum(np.sin(2 * np.pi * _dot(p, d)) for d in self.wave_dirs) / max(len(self.wave_dirs), 1)
            return (0.5 + 0.5 * value).astype(np.float32)
        if self.pattern == "windows":
            along = np.abs(_dot(p, self.direction))
            frac_a, frac_z = along % 1.0, (points[:, 2] / (1.2 * self.scale)) % 1.0
            return ((frac_a > 0.3) & (frac_a < 0.75) & (frac_z > 0.35) & (frac_z < 0.8)).astype(np.float32)
        # road: asphalt (colour 0) with a dashed centre line and solid edge lines (colour 1) along x.
        x, y = points[:, 0], points[:, 1]
        dashes = (np.abs(y) < 0.08) & (((x + self.offset[0]) / self.scale) % 1.0 < 0.5)
        edges = np.abs(np.abs(y) - (self.road_half_width - 0.3)) < 0.08
        return (dashes | edges).astype(np.float32)

    def colour(self, points: np.ndarray) -> np.ndarray:
        """(N,3) float32 RGB in [0, 1] at world points."""
        weight = self.mix(points)[:, None]
        c0, c1 = np.asarray(self.colors[0], np.float32), np.asarray(self.colors[1], np.float32)
        rgb = (1 - weight) * c0 + weight * c1
        return np.clip(rgb * (1 + self.speckle * cell_noise(points, self.speckle_cell, self.detail_seed))[:, None], 0, 1)


def _dot(points: np.ndarray, direction) -> np.ndarray:
    """Row-wise dot product of (N,3) points with one direction."""
    return np.einsum("ij,j->i", points, np.asarray(direction, points.dtype))


def cell_noise(points: np.ndarray, cell: float, seed: int) -> np.ndarray:
    """A deterministic value in [-1, 1] per cubic cell of side `cell` (integer hash of the cell index)."""
    idx = np.floor(points / cell).astype(np.int64)
    h = (idx[:, 0] * 73856093) ^ (idx[:, 1] * 19349663) ^ (idx[:, 2] * 83492791) ^ (seed * 2654435761)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h >> 7) & 1023).astype(np.float32) / 511.5 - 1.0


def hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    """RGB of an HSV colour (all in [0, 1])."""
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h % 1.0, s, v))  # type: ignore[return-value]


def random_texture(
    rng: np.random.Generator,
    hue: float,
    saturation: tuple[float, float],
    value: tuple[float, float],
    patterns: tuple[str, ...] = ("checker", "stripes", "waves"),
    scale: tuple[float, float] = (0.12, 0.4),
    contrast: float = 0.35,
) -> Texture:
    """A texture whose two colours share `hue` (the second darker by `contrast`, hue nudged)."""
    s, v = rng.uniform(*saturation), rng.uniform(*value)
    first = hsv(hue, s, v)
    second = hsv(hue + rng.uniform(-0.04, 0.04), min(1.0, s * 1.1), v * (1 - contrast))
    period = float(rng.uniform(*scale))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    dirs = rng.normal(size=(3, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return Texture(
        pattern=str(rng.choice(patterns)),
        colors=(first, second),
        scale=period,
        direction=tuple(float(x) for x in direction),
        offset=tuple(float(x) for x in rng.uniform(0.25, 0.75, size=3) * period),
        detail_seed=int(rng.integers(1 << 30)),
        wave_dirs=tuple(tuple(float(x) for x in d * rng.uniform(0.6, 1.4)) for d in dirs),
    )
