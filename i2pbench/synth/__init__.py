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

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path


from ..config import to_mapping
from ..errors import ConfigError
from ..executor import ExecutorConfig, map_tasks
from .config import SynthConfig, synth_config_from, synth_config_from_file
from .layout import LAYOUTS, SynthLayout
from .oracle import MANIFEST, ORACLE_DIR, find_rawdir, oracle_path, read_manifest, read_oracle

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
    executor: ExecutorConfig = ExecutorConfig(),
) -> SynthSummary:
    """Write `scenes` synthetic scenes of `frames` frames each in the native `layout` under `rawdir`.

    An existing non-empty `rawdir` is an error unless `overwrite` is set and it holds a synth.json
    (only folders this generator made are ever deleted). Scenes render on `executor` (each scene has its
    own seeded generator, so the output does not depend on the back end or the worker count).
    """
    LAYOUTS.get(layout)  # PluginError listing the known layouts
    if scenes < 1 or frames < 2:
        raise ConfigError(f"need at least 1 scene and 2 frames (got scenes={scenes}, frames={frames})")
    config = config or SynthConfig()
    rawdir = Path(rawdir)
    if rawdir.exists() and any(rawdir.iterdir()):
        if not overwrite:
            raise ConfigError(f"{rawdir}: exists and is not empty (use --overwrite to replace a synth folder)")
        if not (rawdir / MANIFEST).is_file():
            raise ConfigError(f"{rawdir}: not made by `i2pbench synth` (no {MANIFEST}); refusing to delete it")
    start = time.perf_counter()
    partial = rawdir.with_name(f".{rawdir.name}.partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    jobs = [(partial, layout, index, frames, seed, config) for index in range(scenes)]
    records = [outcome.result() for outcome in map_tasks(_write_scene, jobs, executor, ordered=True)]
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


def _write_scene(job: tuple[Path, str, int, int, int, SynthConfig]) -> dict:
    """Render scene `index` of a layout with its own generator seeded by (seed, index, layout)."""
    rawdir, layout, index, frames, seed, config = job
    cls = LAYOUTS.get(layout)
    return cls().write_scene(rawdir, index, frames, cls.scene_rng(seed, index), config)


__all__ = [
    "LAYOUTS",
    "SynthConfig",
    "SynthLayout",
    "SynthSummary",
    "find_rawdir",
    "oracle_path",
    "read_manifest",
    "read_oracle",
    "synth_config_from",
    "synth_config_from_file",
    "synthesize",
]
