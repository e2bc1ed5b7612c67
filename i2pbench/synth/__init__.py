"""Synthetic raw data in the native layouts of 7-Scenes, TUM RGB-D, RGB-D Scenes v2, ScanNet and KITTI.

`synthesize(rawdir, layout, scenes, frames, seed, config)` builds procedural scenes (indoor rooms with
textured walls, floor, ceiling and objects; a street for KITTI), moves a camera along a smooth path
(hand-held indoors, driving outdoors), ray-casts every sensor on the CPU with Open3D's
RaycastingScene and writes the files exactly as the real dataset names and encodes them, so the real
converters run on it. Output is a pure function of (layout, scenes, frames, seed, config).

Besides the native files, RAWDIR holds:
- `synth.json`: generator, layout, seed, config, and per scene its native path, sequences,
  intrinsics and objects (id, name, kind, texture pattern and colours, bounds in the generator's
  world frame, z up; `T_native_from_world` maps that frame to the one the native poses use).
- `oracle/`: object ids per pixel of every native image and per point of every native point file,
  described in `i2pbench.synth.oracle` (read them with `read_oracle(native_file)`).
  Object ids are per scene: 1.. in build order (indoor: 1 floor, 2 ceiling, 3-6 walls, then the
  objects; street: 1 road, 2 ground, 3-4 sidewalks, then buildings, poles/trees, cars); 0 = no surface.

The folder is written under a temporary name and renamed when complete, so an interrupted run never
leaves a partial RAWDIR.
"""

from __future__ import annotations

import importlib
import json
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import to_mapping
from .config import SynthConfig, synth_config_from, synth_config_from_file
from .oracle import MANIFEST, ORACLE_DIR, find_rawdir, oracle_path, read_manifest, read_oracle

LAYOUTS = {"7scenes": "sevenscenes", "tum": "tum", "rgbdv2": "rgbdv2", "scannet": "scannet", "kitti": "kitti"}  # layout -> writer module
GENERATOR_VERSION = 1


@dataclass
class SynthSummary:
    """What `synthesize` wrote."""

    rawdir: Path
    layout: str
    scenes: list[str]
    files: int
    seconds: float


def synthesize(
    rawdir: str | Path,
    layout: str,
    scenes: int = 2,
    frames: int = 30,
    seed: int = 0,
    config: SynthConfig | None = None,
    overwrite: bool = False,
    workers: int = 1,
) -> SynthSummary:
    """Write `scenes` synthetic scenes of `frames` frames each in the native `layout` under `rawdir`.

    An existing non-empty `rawdir` is an error unless `overwrite` is set and it holds a synth.json
    (only folders this generator made are ever deleted). `workers` > 1 renders scenes in that many
    processes (each scene has its own seeded generator, so the output does not depend on it).
    """
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    if scenes < 1 or frames < 2:
        raise ValueError(f"need at least 1 scene and 2 frames (got scenes={scenes}, frames={frames})")
    config = config or SynthConfig()
    rawdir = Path(rawdir)
    if rawdir.exists() and any(rawdir.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{rawdir}: exists and is not empty (use --overwrite to replace a synth folder)")
        if not (rawdir / MANIFEST).is_file():
            raise FileExistsError(f"{rawdir}: not made by `i2pbench synth` (no {MANIFEST}); refusing to delete it")
    start = time.perf_counter()
    partial = rawdir.with_name(f".{rawdir.name}.partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    jobs = [(partial, layout, index, frames, seed, config) for index in range(scenes)]
    if workers > 1 and scenes > 1:
        with ProcessPoolExecutor(min(workers, scenes)) as pool:
            records = list(pool.map(_write_scene, *zip(*jobs)))
    else:
        records = [_write_scene(*job) for job in jobs]
    manifest = {
        "generator": "i2pbench.synth",
        "version": GENERATOR_VERSION,
        "layout": layout,
        "seed": seed,
        "frames": frames,
        "config": to_mapping(config),
        "oracle": f"{ORACLE_DIR}/<native path>.objects.png (uint16 per pixel) or .objects.npy (uint16 per point); 0 = no surface",
        "scenes": records,
    }
    (partial / MANIFEST).write_text(json.dumps(manifest, indent=1))
    files = sum(1 for p in partial.rglob("*") if p.is_file())
    if rawdir.exists():
        shutil.rmtree(rawdir)
    partial.rename(rawdir)
    return SynthSummary(rawdir, layout, [r["name"] for r in records], files, time.perf_counter() - start)


def _write_scene(rawdir: Path, layout: str, index: int, frames: int, seed: int, config: SynthConfig) -> dict:
    """Render scene `index` of a layout with its own generator seeded by (seed, index, layout)."""
    write_scene = importlib.import_module(f".{LAYOUTS[layout]}", __name__).write_scene
    rng = np.random.default_rng([seed, index, list(LAYOUTS).index(layout)])
    return write_scene(rawdir, index, frames, rng, config)


__all__ = [
    "LAYOUTS",
    "SynthConfig",
    "SynthSummary",
    "find_rawdir",
    "oracle_path",
    "read_manifest",
    "read_oracle",
    "synth_config_from",
    "synth_config_from_file",
    "synthesize",
]
