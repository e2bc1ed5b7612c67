"""Writing datasets of I2P samples (format_version 2): per scene, atomic sample and cloud tables, and a
manifest per dataset.

Layout: `DATA/<dataset>/<scene>/part-NNNNN.parquet` (samples, one row group each),
`DATA/<dataset>/<scene>/clouds-NNNNN.parquet` (clouds, one row and one row group each) and
`DATA/<dataset>/manifest.json`. A scene is written to temporary files, by one writer or by several (one
per part, `DatasetWriter.scene_writer(scene, part)`, each in its own process), and renamed into place by
`DatasetWriter.commit` only when complete, so an interrupted run leaves no partial file (its temporary
files are removed by the next run, `clear_temporaries`); a scene listed in the manifest with the same
parameters is skipped on a rerun unless `overwrite` is set. `rewrite_scene` replaces the samples of
existing parts (migration, re-segmentation) with the same guarantee per part.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .arrow_codec import binary_column, fixed_list, nested_list
from .errors import FormatError
from .format import CLOUD_ARRAYS, CLOUD_GLOB, CLOUD_SCHEMA, CONVENTIONS, FORMAT_VERSION, MEDIA_COLUMNS, METADATA_KEY, PART_GLOB, SAMPLE_SCHEMA, MediaEncoding, name_problem, sample_compression
from .manifest import MANIFEST, file_sha256, read_manifest, sha256_file
from .reader import cloud_groups
from .sample import CloudRow, Sample, samples_to_rows

__all__ = ["MANIFEST", "read_manifest", "sha256_file"]  # re-exported: the manifest's helpers live in `manifest`

log = logging.getLogger(__name__)

SAMPLE_ROW_GROUP = 1  # one sample per row group: reading one sample reads nothing else
BATCH_ROWS = 16  # samples turned into one Arrow table before they are written
STATISTICS_COLUMNS = ("sample_id", "dataset", "scene", "sequence", "frame", "split", "cloud_id")  # min/max of media blobs help no one
# Cloud buffers decode with LZ4 at memory speed (zstd: ~10 % smaller, 2.5x slower to read).
CLOUD_OPTIONS = dict(compression="LZ4", use_dictionary=False, write_statistics=["cloud_id", "n_points"])
PART_BYTES = 256 * 1024 * 1024


def rows_to_table(rows: Sequence[dict[str, Any]], schema: pa.Schema, metadata: dict[str, Any] | None = None) -> pa.Table:
    """An Arrow table with `schema` from encoded rows (see `sample.sample_to_row`); media bytes are not copied."""
    columns = []
    for f in schema:
        values = [r[f.name] for r in rows]
        if f.name in MEDIA_COLUMNS:
            columns.append(binary_column(values))
        elif pa.types.is_fixed_size_list(f.type):
            columns.append(fixed_list(values, f.type))
        elif pa.types.is_list(f.type):
            columns.append(nested_list(values, f.type))
        else:
            columns.append(pa.array(values, f.type))
    if metadata is not None:
        schema = schema.with_metadata({METADATA_KEY: json.dumps(metadata, sort_keys=True).encode()})
    return pa.table(columns, schema=schema)


def cloud_table(cloud: CloudRow, metadata: dict[str, Any]) -> pa.Table:
    """The cloud table row of one cloud: its arrays as little-endian buffers (not copied)."""
    arrays = {name: getattr(cloud, name) for name in CLOUD_ARRAYS}
    columns = [pa.array([cloud.cloud_id]), pa.array([len(cloud)], pa.int32())]
    columns += [binary_column([None if a is None else np.ascontiguousarray(a, CLOUD_ARRAYS[n][1])]) for n, a in arrays.items()]
    schema = CLOUD_SCHEMA.with_metadata({METADATA_KEY: json.dumps(metadata, sort_keys=True).encode()})
    return pa.table(columns, schema=schema)


def file_metadata(converter: str, converter_version: str, parameters: dict[str, Any], media: MediaEncoding) -> dict[str, Any]:
    """The schema metadata stored under the key `i2pbench` in every sample and cloud table."""
    return {
        "format_version": FORMAT_VERSION,
        "conventions": CONVENTIONS,
        "converter": converter,
        "converter_version": converter_version,
        "i2pbench_version": __version__,
        "parameters": parameters,
        "media": media.as_dict(),
    }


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


def parameters_key(parameters: dict[str, Any]) -> str:
    """A short stable hash of conversion parameters, to tell whether a finished scene can be reused."""
    return hashlib.sha256(json.dumps(parameters, sort_keys=True, default=str).encode()).hexdigest()[:16]


def scene_files(scene_dir: Path) -> list[Path]:
    """The sample and cloud tables of a scene folder, sorted."""
    return sorted([*scene_dir.glob(PART_GLOB), *scene_dir.glob(CLOUD_GLOB)])


def file_hashes(dataset_dir: Path, paths: Sequence[Path]) -> dict[str, str]:
    """The manifest's `files` entry: SHA-256 by path relative to the dataset folder (kept in this
    process's hash cache, so reading the files back here does not hash them again)."""
    return {p.relative_to(dataset_dir).as_posix(): file_sha256(p) for p in paths}


def check_name(kind: str, name: str) -> str:
    """`name` when it can name a dataset, scene or sequence folder (`kind`); FormatError otherwise."""
    problem = name_problem(name)
    if problem:
        raise FormatError(f"{kind} name {name!r} {problem}")
    return name


TEMP_GLOBS = (".part-*.parquet.tmp", ".clouds-*.parquet.tmp")


class _TableFiles:
    """Temporary Parquet files `.<stem>-NNNNN.parquet.tmp` of one table, rolled over at `part_bytes`
    (`.<stem>-<label>-NNN.parquet.tmp` with a `label`: the files of one of several writers of a scene);
    `commit` renames them to `<stem>-NNNNN.parquet` (`DatasetWriter.commit` numbers labelled ones)."""

    def __init__(self, folder: Path, stem: str, options: dict[str, Any], part_bytes: int, first_index: int = 0, label: str | None = None):
        self.folder, self.stem, self.options, self.part_bytes = folder, stem, options, part_bytes
        self.first_index, self.label = first_index, label
        self._writer: pq.ParquetWriter | None = None
        self._written = 0
        self.temp: list[Path] = []

    def write(self, table: pa.Table, row_group_size: int) -> None:
        if self._writer is None:
            number = f"{self.first_index + len(self.temp):05d}" if self.label is None else f"{self.label}-{len(self.temp):03d}"
            path = self.folder / f".{self.stem}-{number}.parquet.tmp"
            self.temp.append(path)
            self._writer = pq.ParquetWriter(path, table.schema, **self.options)
            self._written = 0
        self._writer.write_table(table, row_group_size=row_group_size)
        self._written += table.nbytes
        if self._written >= self.part_bytes:
            self.close()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def commit(self) -> list[Path]:
        self.close()
        final = []
        for tmp in self.temp:
            path = _final(tmp)
            os.replace(tmp, path)
            final.append(path)
        return final

    def abort(self) -> None:
        self.close()
        for tmp in self.temp:
            tmp.unlink(missing_ok=True)


class CloudWriter:
    """Streams the distinct clouds of one scene into temporary cloud tables, each cloud once."""

    def __init__(self, folder: Path, metadata: dict[str, Any], part_bytes: int | None = None, first_index: int = 0, label: str | None = None):
        self.metadata = {**metadata, "table": "clouds"}
        self.files = _TableFiles(folder, "clouds", CLOUD_OPTIONS, part_bytes or PART_BYTES, first_index, label)
        self.ids: set[str] = set()

    def add(self, cloud: CloudRow) -> None:
        """Write a cloud unless one with its id (hence its content) was written already."""
        if cloud.cloud_id in self.ids:
            return
        self.ids.add(cloud.cloud_id)
        self.files.write(cloud_table(cloud, self.metadata), row_group_size=1)


class PartWriter:
    """Streams samples of one scene into temporary sample tables and their clouds into `clouds`;
    `commit` renames the sample tables into place (commit the clouds first)."""

    def __init__(self, scene_dir: Path, metadata: dict[str, Any], clouds: CloudWriter, part_bytes: int | None = None, label: str | None = None):
        self.metadata = {**metadata, "table": "samples"}
        self.media = MediaEncoding(**{k: metadata["media"][k] for k in ("image", "depth")})
        codecs = sample_compression(self.media)
        options = dict(compression=codecs, use_dictionary=False, write_statistics=list(STATISTICS_COLUMNS))  # no dictionary in one-row groups
        self.files = _TableFiles(scene_dir, "part", options, part_bytes or PART_BYTES, label=label)
        self.clouds = clouds
        self._rows: list[dict[str, Any]] = []
        self.count = 0

    def add_rows(self, rows: Sequence[dict[str, Any]]) -> None:
        """Queue samples already encoded by `sample.samples_to_rows` (e.g. in a worker process) with this
        writer's media encoding."""
        for row in rows:
            self.clouds.add(row["cloud"])
            self._rows.append(row)
            self.count += 1
        if len(self._rows) >= BATCH_ROWS:
            self._flush()

    def _flush(self) -> None:
        if self._rows:
            self.files.write(rows_to_table(self._rows, SAMPLE_SCHEMA, self.metadata), row_group_size=SAMPLE_ROW_GROUP)
            self._rows = []

    def finish(self) -> None:
        """Write the queued samples and close the temporary files."""
        self._flush()
        self.files.close()

    def commit(self) -> list[Path]:
        """Finish writing and rename the parts to `part-NNNNN.parquet`; returns their final paths."""
        self._flush()
        return self.files.commit()

    def abort(self) -> None:
        """Drop everything written so far."""
        self._rows = []
        self.files.abort()


@dataclass(frozen=True)
class StagedScene:
    """A scene (or one part of it) written to temporary files, not in place yet: what `DatasetWriter.commit`
    renames and records (picklable: a worker can write a part and leave the commit to the process that owns
    the manifest; `joined` makes one scene of its parts)."""

    scene: str
    clouds: tuple[Path, ...]
    parts: tuple[Path, ...]
    splits: dict[str, int]
    n_samples: int
    n_clouds: int
    skipped: tuple[dict[str, Any], ...]

    def abort(self) -> None:
        """Delete the temporary files."""
        for path in (*self.clouds, *self.parts):
            path.unlink(missing_ok=True)

    @staticmethod
    def joined(scene: str, parts: Sequence[StagedScene], skipped: Sequence[dict[str, Any]]) -> StagedScene:
        """One scene of its staged parts, in order (their files numbered in that order on commit), with
        the scene's `skipped` entries (`skip_entry`)."""
        splits: Counter = Counter()
        for part in parts:
            splits.update(part.splits)
        clouds = tuple(p for part in parts for p in part.clouds)
        files = tuple(p for part in parts for p in part.parts)
        return StagedScene(scene, clouds, files, dict(splits), sum(p.n_samples for p in parts), sum(p.n_clouds for p in parts), tuple(skipped))


def skip_entry(frame: Any, path: str | os.PathLike | None, reason: str, detail: str = "") -> dict[str, Any]:
    """A skipped frame as the manifest records it (logged as a warning): `reason` is a short code (e.g.
    `missing_pose`), `detail` the message."""
    entry = {"frame": frame, "path": None if path is None else str(path), "reason": reason, "detail": detail}
    log.warning("skipped frame %s (%s): %s %s", frame, entry["path"], reason, detail)
    return entry


@dataclass
class SceneWriter:
    """Collects the samples and skipped frames of one scene into temporary files (`DatasetWriter.scene`,
    or `DatasetWriter.scene_writer` + `stage` + `DatasetWriter.commit`)."""

    scene: str
    parts: PartWriter
    skipped: list[dict[str, Any]] = field(default_factory=list)
    splits: Counter = field(default_factory=Counter)

    def add(self, sample: Sample) -> None:
        """Write one sample."""
        self.add_rows(samples_to_rows([sample], self.parts.media))

    def add_rows(self, rows: Sequence[dict[str, Any]]) -> None:
        """Write samples already encoded by `samples_to_rows`, so that encoding can run in workers."""
        self.parts.add_rows(rows)
        self.splits.update(row["split"] for row in rows)

    def skip(self, frame: Any, path: str | os.PathLike | None, reason: str, detail: str = "") -> None:
        """Record a frame that was left out (see `skip_entry`)."""
        self.skipped.append(skip_entry(frame, path, reason, detail))

    @property
    def count(self) -> int:
        return self.parts.count

    def stage(self) -> StagedScene:
        """Finish the temporary files (nothing is renamed yet)."""
        self.parts.finish()
        clouds = self.parts.clouds
        clouds.files.close()
        return StagedScene(self.scene, tuple(clouds.files.temp), tuple(self.parts.files.temp), dict(self.splits), self.count, len(clouds.ids), tuple(self.skipped))

    def abort(self) -> None:
        """Drop everything written so far."""
        self.parts.abort()
        self.parts.clouds.files.abort()


class DatasetWriter:
    """Writes one dataset under DATA/<dataset>/, scene by scene, keeping manifest.json up to date.

    Every scene entry of the manifest records the parameters it was prepared with; the top-level
    `parameters` are the latest run's, and `mixed_parameters` lists the scenes with samples prepared with
    others (kept when `--overwrite --scenes` redid only some scenes with new parameters); a scene that gave
    no sample is never mixed: any later run replaces it."""

    def __init__(
        self,
        root: str | os.PathLike,
        dataset: str,
        converter: str,
        converter_version: str,
        parameters: dict[str, Any],
        overwrite: bool = False,
        media: MediaEncoding | None = None,
    ):
        self.dataset_dir = Path(root) / check_name("dataset", dataset)
        self.dataset = dataset
        self.parameters = parameters
        self.overwrite = overwrite
        self.key = parameters_key(parameters)
        self.metadata = file_metadata(converter, converter_version, parameters, media or MediaEncoding())
        self.manifest = read_manifest(self.dataset_dir) or {
            "dataset": dataset,
            "converter": converter,
            "converter_version": converter_version,
            "scenes": {},
        }
        self.dataset_dir.mkdir(parents=True, exist_ok=True)

    def is_done(self, scene: str) -> bool:
        """True when the scene was finished with the same parameters, has samples, and its files are all
        there (a scene that gave no sample is tried again: its raw data may have been fixed)."""
        entry = self.manifest["scenes"].get(scene)
        if self.overwrite or entry is None or entry.get("parameters_key") != self.key or not entry.get("n_samples"):
            return False
        return all((self.dataset_dir / rel).exists() for rel in entry["files"])

    def scene_writer(self, scene: str, part: int | None = None) -> SceneWriter:
        """A writer of one scene's temporary files (`stage` it, then `commit` the staged scene here or
        after it came back from a worker), or with `part` of that part's own temporary files, so that
        several writers, one per part, can write a scene at once (`StagedScene.joined` them, then commit).
        Picklable until it writes: a worker process can be given it (its paths are absolute)."""
        scene_dir = self.dataset_dir.absolute() / check_name("scene", scene)
        scene_dir.mkdir(parents=True, exist_ok=True)
        label = None if part is None else f"{part:05d}"
        return SceneWriter(scene, PartWriter(scene_dir, self.metadata, CloudWriter(scene_dir, self.metadata, label=label), label=label))

    def clear_temporaries(self, scene: str) -> list[Path]:
        """Delete the temporary files a killed run left in a scene folder (call before writing the scene,
        not while any of its writers runs); returns them."""
        scene_dir = self.dataset_dir / check_name("scene", scene)
        stale = [p for glob in TEMP_GLOBS for p in scene_dir.glob(glob)]
        for path in stale:
            path.unlink()
        return stale

    @contextmanager
    def scene(self, scene: str) -> Iterator[SceneWriter]:
        """Write one scene atomically: on any exception nothing of it is kept."""
        self.clear_temporaries(scene)
        writer = self.scene_writer(scene)
        try:
            yield writer
        except BaseException:
            writer.abort()
            raise
        self.commit(writer.stage())

    def commit(self, staged: StagedScene) -> None:
        """Rename a staged scene's files into place (clouds first, then samples), numbered in their staged
        order (`clouds-00000`, ... and `part-00000`, ...), delete the scene's files it replaces, and record
        it in the manifest (written through a rename: the scene is done only once that is in place)."""
        scene_dir = self.dataset_dir / staged.scene
        old = set(scene_files(scene_dir))
        paths = [scene_dir / f"{stem}-{k:05d}.parquet" for stem, temp in (("clouds", staged.clouds), ("part", staged.parts)) for k in range(len(temp))]
        for tmp, path in zip((*staged.clouds, *staged.parts), paths):
            os.replace(tmp, path)
        for stale in old - set(paths):
            stale.unlink()
        scenes = self.manifest["scenes"]
        scenes[staged.scene] = {
            "format_version": FORMAT_VERSION,
            "parameters_key": self.key,
            "parameters": self.parameters,
            "samples": dict(staged.splits),
            "n_samples": staged.n_samples,
            "n_clouds": staged.n_clouds,
            "skipped": dict(Counter(s["reason"] for s in staged.skipped)),
            "skipped_frames": list(staged.skipped),
            "files": file_hashes(self.dataset_dir, paths),
        }
        self.manifest["format_version"] = min(e.get("format_version", 1) for e in scenes.values())
        self.manifest["parameters"] = self.parameters
        mixed = sorted(name for name, e in scenes.items() if e.get("n_samples") and e.get("parameters_key") != self.key)
        self.manifest.pop("mixed_parameters", None)
        if mixed:
            self.manifest["mixed_parameters"] = mixed
        write_json_atomic(self.dataset_dir / MANIFEST, self.manifest)


def _final(tmp: Path) -> Path:
    """`.<name>.tmp` -> `<name>`."""
    return tmp.with_name(tmp.name[1 : -len(".tmp")])


def scene_parameters(manifest: dict[str, Any], scene: str) -> dict[str, Any]:
    """The parameters a scene was prepared with: its own entry's, else (manifests written before scenes
    recorded them) the dataset's."""
    entry = manifest.get("scenes", {}).get(scene) or {}
    return entry.get("parameters") or manifest.get("parameters") or {}


def record_rewrite(dataset_dir: Path, scene: str, files: Sequence[Path], extra: dict[str, Any]) -> bool:
    """After `rewrite_scene`: the scene's manifest entry lists its files with fresh hashes, is marked
    format_version 2 and gets `extra`; the dataset's format_version is its oldest scene's. Returns False
    (and writes nothing) when the dataset has no manifest entry for the scene."""
    manifest = read_manifest(dataset_dir)
    entry = (manifest or {}).get("scenes", {}).get(scene)
    if entry is None:
        return False
    entry.update(extra, format_version=FORMAT_VERSION, files=file_hashes(dataset_dir, files))
    old = manifest.get("format_version", 1)
    manifest["format_version"] = min(e.get("format_version", old) for e in manifest["scenes"].values())
    write_json_atomic(dataset_dir / MANIFEST, manifest)
    return True


def next_index(scene_dir: Path, glob: str) -> int:
    """One past the highest NNNNN of the files matching `glob` (`stem-NNNNN.parquet`) in a folder."""
    numbers = [int(p.stem.rsplit("-", 1)[1]) for p in scene_dir.glob(glob)]
    return max(numbers, default=-1) + 1


def rewrite_scene(
    scene_dir: Path,
    parts: Sequence[Path],
    produce: Callable[[Path], tuple[list[Sample], dict[str, Any]]],
) -> list[Path]:
    """Replace the samples of some parts of a scene by `produce(part)` -> (samples, file metadata of the
    new part, whose `media` says how to encode them), writing format_version 2. New clouds go to new cloud
    tables, which are in place before any part is replaced; each part is then replaced by a rename, and
    cloud tables no part refers to any more are removed. An interruption leaves each part old or new,
    both readable. Returns the scene's files afterwards."""
    tmpdir = scene_dir / ".rewrite.tmp"
    shutil.rmtree(tmpdir, ignore_errors=True)
    tmpdir.mkdir()
    clouds: CloudWriter | None = None
    done: list[tuple[Path, list[Path]]] = []
    try:
        for part in parts:
            samples, metadata = produce(part)
            metadata = {**metadata, "format_version": FORMAT_VERSION}
            if clouds is None:
                clouds = CloudWriter(tmpdir, metadata, first_index=next_index(scene_dir, CLOUD_GLOB))
            part_tmp = tmpdir / part.stem
            part_tmp.mkdir()
            writer = PartWriter(part_tmp, metadata, clouds, part_bytes=1 << 62)
            for k in range(0, len(samples), BATCH_ROWS):
                writer.add_rows(samples_to_rows(samples[k : k + BATCH_ROWS], writer.media))
            done.append((part, writer.commit()))
        for path in [] if clouds is None else clouds.files.commit():
            os.replace(path, scene_dir / path.name)
        for part, written in done:
            if written:
                os.replace(written[0], part)
            else:
                part.unlink()
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    remove_unreferenced_clouds(scene_dir)
    return scene_files(scene_dir)


def remove_unreferenced_clouds(scene_dir: Path) -> list[Path]:
    """Delete the cloud tables of a scene whose clouds no sample table refers to; returns them."""
    referenced: set[str] = set()
    for part in scene_dir.glob(PART_GLOB):
        if "cloud_id" in pq.read_schema(part).names:
            referenced.update(pq.read_table(part, columns=["cloud_id"])["cloud_id"].unique().to_pylist())
    removed = []
    for path in scene_dir.glob(CLOUD_GLOB):
        if not referenced.intersection(cloud_groups(pq.ParquetFile(path))):
            path.unlink()
            removed.append(path)
    return removed
