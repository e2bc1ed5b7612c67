"""Migrating a data root to format_version 2 in place (`i2pbench migrate DATA`).

Each scene with format_version 1 parts is rewritten by `store.rewrite_scene`: its samples are decoded
and written again with their clouds moved to the scene's cloud tables (each distinct cloud once) and
their media in the chosen encodings; the samples read back are identical. The manifest's entry for the
scene gets the new files' hashes, and the parameters gain the media encodings, so that the migrated
dataset is what `prepare` with those encodings writes. Scenes already in format_version 2 are left as
they are, so an interrupted migration is finished by running it again.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .format import MediaEncoding
from .reader import PartReader, find_parts
from .sample import Sample
from .store import parameters_key, read_manifest, record_rewrite, rewrite_scene, write_json_atomic


@dataclass
class MigrationReport:
    """Per migrated scene (`dataset/scene`): samples, and bytes on disk before and after."""

    samples: dict[str, int] = field(default_factory=dict)
    bytes_before: dict[str, int] = field(default_factory=dict)
    bytes_after: dict[str, int] = field(default_factory=dict)
    unchanged: list[str] = field(default_factory=list)


def _with_media(parameters: dict[str, Any], media: MediaEncoding) -> dict[str, Any]:
    return {**parameters, "image_encoding": media.image, "depth_encoding": media.depth}


def _update_parameters(dataset_dir: Path, scene: str, media: MediaEncoding) -> None:
    manifest = read_manifest(dataset_dir)
    if manifest is None or scene not in manifest.get("scenes", {}):
        return
    entry = manifest["scenes"][scene]
    manifest["parameters"] = _with_media(manifest.get("parameters", {}), media)
    if "parameters" in entry:  # scenes record their own parameters since --overwrite --scenes may mix them
        entry["parameters"] = _with_media(entry["parameters"], media)
    entry["parameters_key"] = parameters_key(entry.get("parameters", manifest["parameters"]))
    write_json_atomic(dataset_dir / "manifest.json", manifest)


def migrate_data(root: str | os.PathLike, media: MediaEncoding | None = None, progress: Callable[[str], None] | None = None) -> MigrationReport:
    """Rewrite every format_version 1 scene under `root` in format_version 2 (see the module docstring)."""
    media = media or MediaEncoding()
    report = MigrationReport()
    parts = find_parts(root)
    if not parts:
        raise FileNotFoundError(f"{root}: no parts found")
    for scene_dir in sorted({p.parent for p in parts}):
        key = f"{scene_dir.parent.name}/{scene_dir.name}"
        old = [p for p in parts if p.parent == scene_dir and PartReader(p).version == 1]
        if not old:
            report.unchanged.append(key)
            continue
        report.bytes_before[key] = sum(p.stat().st_size for p in scene_dir.glob("*.parquet"))
        count = 0

        def produce(part: Path) -> tuple[list[Sample], dict[str, Any]]:
            nonlocal count
            reader = PartReader(part)
            samples = reader.decode(reader.read_groups(range(reader.num_row_groups)))
            count += len(samples)
            return samples, {**reader.meta, "parameters": _with_media(reader.meta.get("parameters", {}), media), "media": media.as_dict()}

        files = rewrite_scene(scene_dir, old, produce)
        _update_parameters(scene_dir.parent, scene_dir.name, media)
        record_rewrite(scene_dir.parent, scene_dir.name, files, {})
        report.samples[key] = count
        report.bytes_after[key] = sum(p.stat().st_size for p in files)
        if progress is not None:
            progress(f"{key}: {count} samples, {report.bytes_before[key] / 1e6:.1f} MB -> {report.bytes_after[key] / 1e6:.1f} MB")
    return report
