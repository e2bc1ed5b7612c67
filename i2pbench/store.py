"""Writing datasets of I2P samples: atomic Parquet parts per scene and a manifest per dataset.

Layout: `DATA/<dataset>/<scene>/part-NNNNN.parquet` and `DATA/<dataset>/manifest.json`.
A scene is written to temporary files and renamed into place only when complete, so an
interrupted run leaves no partial part; a scene listed in the manifest with the same
parameters is skipped on a rerun unless `overwrite` is set.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .arrow_codec import fixed_list, nested_list
from .format import CONVENTIONS, FORMAT_VERSION, METADATA_KEY, SAMPLE_SCHEMA, column_compression
from .sample import Sample, sample_to_row

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
ROW_GROUP_SIZE = 64
DICTIONARY_COLUMNS = ("dataset", "scene", "sequence", "split")
# Byte-stream-split makes the float cloud both smaller and faster to decode than plain encoding.
FLOAT_LEAVES = ("points.list.element.list.element",)
PART_BYTES = 256 * 1024 * 1024


def rows_to_table(rows: Sequence[dict[str, Any]], metadata: dict[str, Any] | None = None) -> pa.Table:
    """An Arrow table with SAMPLE_SCHEMA from encoded rows (see `sample_to_row`)."""
    columns = []
    for f in SAMPLE_SCHEMA:
        values = [r[f.name] for r in rows]
        if pa.types.is_fixed_size_list(f.type):
            columns.append(fixed_list(values, f.type))
        elif pa.types.is_list(f.type):
            columns.append(nested_list(values, f.type))
        else:
            columns.append(pa.array(values, f.type))
    schema = SAMPLE_SCHEMA
    if metadata is not None:
        schema = schema.with_metadata({METADATA_KEY: json.dumps(metadata, sort_keys=True).encode()})
    return pa.Table.from_arrays(columns, schema=schema)


def file_metadata(converter: str, converter_version: str, parameters: dict[str, Any]) -> dict[str, Any]:
    """The schema metadata stored under the key `i2pbench` in every part."""
    return {
        "format_version": FORMAT_VERSION,
        "conventions": CONVENTIONS,
        "converter": converter,
        "converter_version": converter_version,
        "i2pbench_version": __version__,
        "parameters": parameters,
    }


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write JSON through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True))
    os.replace(tmp, path)


def write_frame_atomic(path: Path, frame: Any) -> None:
    """Write a pandas DataFrame as Parquet (no index) through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def read_manifest(dataset_dir: Path) -> dict[str, Any] | None:
    """The dataset's manifest, or None when it has none."""
    path = Path(dataset_dir) / MANIFEST
    return json.loads(path.read_text()) if path.exists() else None


def parameters_key(parameters: dict[str, Any]) -> str:
    """A short stable hash of conversion parameters, to tell whether a finished scene can be reused."""
    return hashlib.sha256(json.dumps(parameters, sort_keys=True, default=str).encode()).hexdigest()[:16]


class PartWriter:
    """Streams samples of one scene into temporary Parquet parts; `commit` renames them into place."""

    def __init__(self, scene_dir: Path, metadata: dict[str, Any], part_bytes: int = PART_BYTES):
        self.scene_dir = scene_dir
        self.metadata = metadata
        self.part_bytes = part_bytes
        self._rows: list[dict[str, Any]] = []
        self._writer: pq.ParquetWriter | None = None
        self._written = 0
        self._temp_parts: list[Path] = []
        self.count = 0

    def add(self, sample: Sample) -> None:
        self.add_row(sample_to_row(sample))

    def add_row(self, row: dict[str, Any]) -> None:
        """Queue one sample already encoded by `sample_to_row` (e.g. in a worker process)."""
        self._rows.append(row)
        self.count += 1
        if len(self._rows) >= ROW_GROUP_SIZE:
            self._flush()

    def _flush(self) -> None:
        if not self._rows:
            return
        table = rows_to_table(self._rows, self.metadata)
        self._rows = []
        if self._writer is None:
            path = self.scene_dir / f".part-{len(self._temp_parts):05d}.parquet.tmp"
            self._temp_parts.append(path)
            self._writer = pq.ParquetWriter(
                path,
                table.schema,
                compression=column_compression(),
                use_dictionary=list(DICTIONARY_COLUMNS),
                use_byte_stream_split=list(FLOAT_LEAVES),
            )
            self._written = 0
        self._writer.write_table(table, row_group_size=ROW_GROUP_SIZE)
        self._written += table.nbytes
        if self._written >= self.part_bytes:
            self._writer.close()
            self._writer = None

    def commit(self) -> list[Path]:
        """Finish writing and rename the parts to `part-NNNNN.parquet`; returns their final paths."""
        self._flush()
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        final = []
        for k, tmp in enumerate(self._temp_parts):
            path = self.scene_dir / f"part-{k:05d}.parquet"
            os.replace(tmp, path)
            final.append(path)
        return final

    def abort(self) -> None:
        """Drop everything written so far."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        for tmp in self._temp_parts:
            tmp.unlink(missing_ok=True)


@dataclass
class SceneWriter:
    """Collects the samples and skipped frames of one scene (used inside `DatasetWriter.scene`)."""

    parts: PartWriter
    skipped: list[dict[str, Any]] = field(default_factory=list)
    splits: Counter = field(default_factory=Counter)

    def add(self, sample: Sample) -> None:
        """Write one sample."""
        self.parts.add(sample)
        self.splits[sample.split] += 1

    def add_row(self, row: dict[str, Any]) -> None:
        """Write one sample already encoded by `sample_to_row`, so that encoding can run in workers."""
        self.parts.add_row(row)
        self.splits[row["split"]] += 1

    def skip(self, frame: Any, path: str | os.PathLike | None, reason: str, detail: str = "") -> None:
        """Record a frame that was left out: `reason` is a short code (e.g. `missing_pose`), `detail` the message."""
        entry = {"frame": frame, "path": None if path is None else str(path), "reason": reason, "detail": detail}
        log.warning("skipped frame %s (%s): %s %s", frame, entry["path"], reason, detail)
        self.skipped.append(entry)

    @property
    def count(self) -> int:
        return self.parts.count


class DatasetWriter:
    """Writes one dataset under DATA/<dataset>/, scene by scene, keeping manifest.json up to date."""

    def __init__(
        self,
        root: str | os.PathLike,
        dataset: str,
        converter: str,
        converter_version: str,
        parameters: dict[str, Any],
        overwrite: bool = False,
    ):
        self.dataset_dir = Path(root) / dataset
        self.dataset_dir.mkdir(parents=True, exist_ok=True)
        self.dataset = dataset
        self.parameters = parameters
        self.overwrite = overwrite
        self.key = parameters_key(parameters)
        self.metadata = file_metadata(converter, converter_version, parameters)
        self.manifest = read_manifest(self.dataset_dir) or {
            "format_version": FORMAT_VERSION,
            "dataset": dataset,
            "converter": converter,
            "converter_version": converter_version,
            "scenes": {},
        }
        self.manifest["parameters"] = parameters

    def is_done(self, scene: str) -> bool:
        """True when the scene was finished with the same parameters and its files are all there."""
        entry = self.manifest["scenes"].get(scene)
        if self.overwrite or entry is None or entry.get("parameters_key") != self.key:
            return False
        return all((self.dataset_dir / rel).exists() for rel in entry["files"])

    @contextmanager
    def scene(self, scene: str) -> Iterator[SceneWriter]:
        """Write one scene atomically: on any exception nothing of it is kept."""
        scene_dir = self.dataset_dir / scene
        scene_dir.mkdir(parents=True, exist_ok=True)
        writer = SceneWriter(PartWriter(scene_dir, self.metadata))
        try:
            yield writer
        except BaseException:
            writer.parts.abort()
            raise
        for old in scene_dir.glob("part-*.parquet"):
            old.unlink()
        paths = writer.parts.commit()
        reasons = Counter(s["reason"] for s in writer.skipped)
        self.manifest["scenes"][scene] = {
            "parameters_key": self.key,
            "samples": dict(writer.splits),
            "n_samples": writer.count,
            "skipped": dict(reasons),
            "skipped_frames": writer.skipped,
            "files": {str(p.relative_to(self.dataset_dir)): sha256_file(p) for p in paths},
        }
        write_json_atomic(self.dataset_dir / MANIFEST, self.manifest)
