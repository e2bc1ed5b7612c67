"""The image side's coarse patches: a pyramid of grids over the model-input image, each patch a block
of pixels of which every `stride`-th row and column takes part in fine matching (as MATR)."""

from __future__ import annotations

import numpy as np


def patch_grids(coarse_grid: tuple[int, int], levels: int) -> list[tuple[int, int]]:
    """(rows, cols) of every level: the coarse grid, then halved per level."""
    rows, cols = coarse_grid
    return [(rows // 2**level, cols // 2**level) for level in range(levels)]


def patch_pixels(height: int, width: int, grid: tuple[int, int], stride: int) -> np.ndarray:
    """(rows * cols, K) flat pixel indices (v * width + u) of each patch of a grid, patches row-major,
    every `stride`-th pixel of the patch block (K = (block_h / stride) * (block_w / stride))."""
    rows, cols = grid
    bh, bw = height // rows, width // cols
    v = np.arange(0, bh, stride)
    u = np.arange(0, bw, stride)
    local = (v[:, None] * width + u[None, :]).reshape(-1)  # offsets inside one block
    corner = (np.arange(rows)[:, None] * bh * width + np.arange(cols)[None, :] * bw).reshape(-1)
    return (corner[:, None] + local[None, :]).astype(np.int64)


def patch_pyramid(height: int, width: int, coarse_grid: tuple[int, int], levels: int, stride: int) -> list[np.ndarray]:
    """`patch_pixels` of every level; the coarse features are ordered level by level in this order."""
    return [patch_pixels(height, width, grid, stride) for grid in patch_grids(coarse_grid, levels)]


def patch_positions(grid: tuple[int, int], fidelity: str) -> np.ndarray:
    """(rows * cols, 2) patch positions, row-major (the 2D positional input): project = centres as
    (u, v) in [-1, 1] image coordinates; official = (row, col) on a corner-aligned [0, 1] grid
    (vision3d's normalised `create_meshgrid`: linspace(0, 1, rows) x linspace(0, 1, cols))."""
    rows, cols = grid
    if fidelity == "official":
        r = np.linspace(0.0, 1.0, rows, dtype=np.float32)
        c = np.linspace(0.0, 1.0, cols, dtype=np.float32)
        rr, cc = np.meshgrid(r, c, indexing="ij")
        return np.stack([rr.reshape(-1), cc.reshape(-1)], 1)
    u = (np.arange(cols) + 0.5) / cols * 2 - 1
    v = (np.arange(rows) + 0.5) / rows * 2 - 1
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.reshape(-1), vv.reshape(-1)], 1).astype(np.float32)
