"""Reading I2P datasets of format_version 1 and 2: discover parts under a data root, filter, decode rows
into `Sample`s (joining each format_version 2 sample with its cloud).

Open Parquet files and decoded clouds are cached per reader and per process; a `SampleReader` pickles
without them (e.g. into DataLoader workers), which open the files again on first use.
"""

from __future__ import annotations

import difflib
import json
import os
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from . import imageio
from .errors import FormatError, NotFoundError
from .arrow_codec import split_fixed, split_list, split_struct_list
from .format import CLOUD_ARRAYS, CLOUD_GLOB, CLOUD_SCHEMA, ENCODED_MEDIA, MEDIA_COLUMNS, METADATA_KEY, PART_GLOB, PNG_MEDIA, READABLE_VERSIONS, SCHEMAS
from .manifest import verified_sha256
from .sample import EDGE_DTYPE, Sample

Cloud = tuple[np.ndarray, np.ndarray, np.ndarray | None]  # points Nx3 float32, colours Nx3 uint8, seg3d
CLOUD_CACHE = 4  # decoded clouds kept per reader (consecutive samples of a fragment share one)
GROUPS_PER_READ = 8  # format_version 2 row groups (samples) read at once when iterating


def _as_set(value: str | Iterable[str] | None) -> set[str] | None:
    if value is None:
        return None
    return {value} if isinstance(value, str) else set(value)


def _metadata(path: Path, schema: pa.Schema) -> dict[str, Any]:
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise FormatError(f"{path}: no '{METADATA_KEY.decode()}' schema metadata")
    meta = json.loads(raw)
    if meta.get("format_version") not in READABLE_VERSIONS:
        raise FormatError(f"{path}: format_version {meta.get('format_version')}, this reader reads {' and '.join(map(str, READABLE_VERSIONS))}")
    return meta


def part_metadata(path: Path) -> dict[str, Any]:
    """The `i2pbench` schema metadata of a sample part; raises FormatError when absent, of an unknown
    version or missing a column of its version."""
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as exc:
        raise FormatError(f"{path}: not a readable Parquet file ({exc})") from None
    meta = _metadata(path, schema)
    missing = [f.name for f in SCHEMAS[meta["format_version"]] if f.name not in schema.names]
    if missing:
        raise FormatError(f"{path}: missing columns {missing}")
    return meta


def find_parts(root: str | os.PathLike, datasets=None, scenes=None) -> list[Path]:
    """Sample part files under a data root (`<dataset>/<scene>/part-*.parquet`), filtered by dataset and scene."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.exists():
        raise NotFoundError(f"{root}: no such data root")
    datasets, scenes = _as_set(datasets), _as_set(scenes)
    parts = []
    for path in sorted(root.glob(f"*/*/{PART_GLOB}")):
        dataset, scene = path.parts[-3], path.parts[-2]
        if datasets is not None and dataset not in datasets:
            continue
        if scenes is not None and scene not in scenes and f"{dataset}/{scene}" not in scenes:
            continue
        parts.append(path)
    return parts


def cloud_groups(handle: pq.ParquetFile, path: Path | str = "<cloud table>") -> dict[str, list[int]]:
    """cloud_id -> its row groups in a cloud table, from the row groups' statistics (a group without
    them has its first id read)."""
    column = handle.schema_arrow.get_field_index("cloud_id")
    out: dict[str, list[int]] = {}
    for g in range(handle.num_row_groups):
        stats = handle.metadata.row_group(g).column(column).statistics
        if stats is not None and stats.has_min_max and stats.min == stats.max:
            cloud_id = stats.min
        else:
            ids = handle.read_row_group(g, columns=["cloud_id"])["cloud_id"].unique().to_pylist()
            if len(ids) != 1:
                raise FormatError(f"{path}: row group {g} holds {len(ids)} clouds, not one")
            cloud_id = ids[0]
        out.setdefault(cloud_id.decode() if isinstance(cloud_id, bytes) else cloud_id, []).append(g)
    return out


class CloudIndex:
    """The clouds of one scene folder: where each cloud_id lives, and its decoded arrays (LRU cached).
    With `verify`, each cloud table's SHA-256 is checked against the dataset's manifest first."""

    def __init__(self, scene_dir: Path, verify: bool = False):
        self.files: dict[Path, pq.ParquetFile] = {}
        self.where: dict[str, tuple[Path, list[int]]] = {}
        for path in sorted(scene_dir.glob(CLOUD_GLOB)):
            if verify:
                verified_sha256(path)
            try:
                handle = pq.ParquetFile(path)
                _metadata(path, handle.schema_arrow)
            except (OSError, pa.ArrowException) as exc:
                raise FormatError(f"{path}: not a readable Parquet file ({exc})") from None
            wrong = [f.name for f in CLOUD_SCHEMA if f.name not in handle.schema_arrow.names or not handle.schema_arrow.field(f.name).type.equals(f.type)]
            if wrong:
                raise FormatError(f"{path}: cloud table columns {wrong} are missing or of another type")
            self.files[path] = handle
            for cloud_id, groups in cloud_groups(handle, path).items():
                self.where.setdefault(cloud_id, (path, groups))
        self._cache: OrderedDict[str, Cloud] = OrderedDict()

    def get(self, cloud_id: str, where: str) -> Cloud:
        """The points, colours and seg3d of a cloud (read-only arrays, shared by the samples using it)."""
        if cloud_id in self._cache:
            self._cache.move_to_end(cloud_id)
            return self._cache[cloud_id]
        if cloud_id not in self.where:
            raise FormatError(f"{where}: cloud {cloud_id} is in no cloud table of the scene")
        path, groups = self.where[cloud_id]
        try:
            table = self.files[path].read_row_groups(groups)
        except (OSError, pa.ArrowException) as exc:
            raise FormatError(f"{path}: cloud {cloud_id} is unreadable ({exc})") from None
        if table.num_rows != 1:
            raise FormatError(f"{path}: cloud {cloud_id} has {table.num_rows} rows, not one")
        try:
            cloud = _cloud_arrays(table)
        except FormatError as exc:
            raise FormatError(f"{path}: cloud {cloud_id}: {exc}") from None
        self._cache[cloud_id] = cloud
        if len(self._cache) > CLOUD_CACHE:
            self._cache.popitem(last=False)
        return cloud


def _cloud_arrays(table: pa.Table) -> Cloud:
    """The read-only arrays of a one-row cloud table, straight on its buffers (no copy)."""
    n = table["n_points"][0].as_py()
    arrays = []
    for name, (shape, dtype) in CLOUD_ARRAYS.items():
        values = _values(table[name])[0]
        if values is None and name != "seg3d":
            raise FormatError(f"{name} is null")
        if values is not None and len(values) != n * int(np.prod(shape)) * dtype.itemsize:
            raise FormatError(f"{name} holds {len(values)} bytes, not the {n} x {dtype.name} x {shape or 1} of n_points")
        arrays.append(None if values is None else np.frombuffer(values, dtype).reshape((n, *shape)))
    return tuple(arrays)


_POOL: tuple[int, ThreadPoolExecutor] | None = None


def _decode_pool() -> ThreadPoolExecutor:
    """Threads for PNG/JPEG decoding (OpenCV releases the GIL); one pool per process (a forked child
    must not reuse its parent's, whose threads it does not have)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="i2pbench-decode"))
    return _POOL[1]


def _decode_row_media(args) -> list[np.ndarray | None] | imageio.ImageDecodeError:
    """The decoded (image, depth, seg2d) of one row, or the ImageDecodeError that stopped it."""
    values, encodings, h, w = args
    shapes = {"image": ((h, w, 3), np.uint8), "depth": ((h, w), np.uint16), "seg2d": ((h, w), np.uint16)}
    try:
        return [None if v is None else imageio.decode_media(v, encodings[c], *shapes[c]) for c, v in zip(MEDIA_COLUMNS, values)]
    except imageio.ImageDecodeError as exc:
        return exc


def _values(column: pa.ChunkedArray) -> list[pa.Buffer | None]:
    """Every value of a binary column as a zero-copy buffer (None for nulls)."""
    out: list[pa.Buffer | None] = []
    for chunk in column.chunks:
        offsets = np.frombuffer(chunk.buffers()[1], np.int32)[chunk.offset : chunk.offset + len(chunk) + 1]
        data, valid = chunk.buffers()[2], chunk.is_valid().to_numpy(zero_copy_only=False)
        out += [data.slice(int(offsets[k]), int(offsets[k + 1] - offsets[k])) if valid[k] else None for k in range(len(chunk))]
    return out


def _media(col: dict[str, pa.ChunkedArray], media: dict[str, str], heights: list, widths: list) -> list:
    """The decoded media of every row: in threads when any column needs an image codec."""
    values = [_values(col[c]) for c in MEDIA_COLUMNS]
    jobs = [([v[k] for v in values], media, heights[k], widths[k]) for k in range(len(heights))]
    if any(media[c] in ENCODED_MEDIA for c in MEDIA_COLUMNS) and len(jobs) > 1:
        return list(_decode_pool().map(_decode_row_media, jobs))
    return [_decode_row_media(job) for job in jobs]


def decode_batch(batch: pa.RecordBatch | pa.Table, path: Path | str = "<memory>", media: dict[str, str] | None = None, clouds: CloudIndex | None = None) -> list[Sample]:
    """Decode sample rows of either format version into samples, checking array lengths. `media` is the
    part's media encodings (format_version 1: PNG) and `clouds` the scene's clouds (format_version 2)."""
    col = {name: batch.column(name) for name in batch.schema.names}
    ids = col["sample_id"].to_pylist()
    v2 = "cloud_id" in col
    if v2 and clouds is None:
        raise FormatError(f"{path}: format_version 2 rows need their scene's cloud tables")
    media = media or PNG_MEDIA.as_dict()
    K = split_fixed(col["intrinsics"], (3, 3))
    T = split_fixed(col["T_cam_from_cloud"], (4, 4))
    if v2:
        cloud_ids = col["cloud_id"].to_pylist()
    else:
        points, colors, seg3d = split_list(col["points"], (3,)), split_list(col["colors"], (3,)), split_list(col["seg3d"])
    edges = split_struct_list(col["edges"], EDGE_DTYPE)
    names = ("dataset", "scene", "sequence", "frame", "split", "image_width", "image_height", "depth_scale", "overlap", "source")
    plain = {name: col[name].to_pylist() for name in names}
    decoded = _media(col, media, plain["image_height"], plain["image_width"])
    samples = []
    for k, sid in enumerate(ids):
        where = f"{path}: sample {sid}"
        if isinstance(decoded[k], imageio.ImageDecodeError):
            raise FormatError(f"{where}: {decoded[k]}")
        image, depth, seg2d = decoded[k]
        try:
            source = json.loads(plain["source"][k]) if plain["source"][k] else {}
        except json.JSONDecodeError as exc:
            raise FormatError(f"{where}: source is not JSON ({exc})") from None
        h, w = plain["image_height"][k], plain["image_width"][k]
        if image.shape[:2] != (h, w):
            raise FormatError(f"{where}: image is {image.shape[1]}x{image.shape[0]}, columns say {w}x{h}")
        for name, array in (("depth", depth), ("seg2d", seg2d)):
            if array is not None and array.shape != (h, w):
                raise FormatError(f"{where}: {name} is {array.shape[1]}x{array.shape[0]}, image is {w}x{h}")
        if v2:
            if cloud_ids[k] is None:
                raise FormatError(f"{where}: cloud_id is null")
            cloud = clouds.get(cloud_ids[k], where)
        else:
            cloud = (points[k], colors[k], seg3d[k])
        if cloud[0] is None or cloud[1] is None:
            raise FormatError(f"{where}: points or colors are null")
        if len(cloud[1]) != len(cloud[0]):
            raise FormatError(f"{where}: {len(cloud[1])} colours for {len(cloud[0])} points")
        if cloud[2] is not None and len(cloud[2]) != len(cloud[0]):
            raise FormatError(f"{where}: {len(cloud[2])} seg3d ids for {len(cloud[0])} points")
        samples.append(
            Sample(
                dataset=plain["dataset"][k],
                scene=plain["scene"][k],
                sequence=plain["sequence"][k],
                frame=plain["frame"][k],
                split=plain["split"][k],
                image=image,
                intrinsics=K[k],
                points=cloud[0],
                colors=cloud[1],
                T_cam_from_cloud=T[k],
                depth=depth,
                depth_scale=plain["depth_scale"][k],
                overlap=plain["overlap"][k],
                seg2d=seg2d,
                seg3d=cloud[2],
                edges=edges[k],
                source=source,
            )
        )
        if samples[-1].sample_id != sid:
            raise FormatError(f"{where}: sample_id does not match dataset/scene/sequence/frame ({samples[-1].sample_id})")
    return samples


class PartReader:
    """One sample part, open: its metadata, row groups and (format_version 2) its scene's clouds."""

    def __init__(self, path: Path, clouds: CloudIndex | None = None):
        self.path = path
        self.meta = part_metadata(path)
        self.version = self.meta["format_version"]
        try:
            self.handle = pq.ParquetFile(path)
        except (OSError, pa.ArrowException) as exc:
            raise FormatError(f"{path}: not a readable Parquet file ({exc})") from None
        self.media = self.meta.get("media", PNG_MEDIA.as_dict())
        self.clouds = clouds if self.version >= 2 else None

    @property
    def num_row_groups(self) -> int:
        return self.handle.num_row_groups

    def group_of_rows(self) -> np.ndarray:
        """The row group of every row, in row order."""
        sizes = [self.handle.metadata.row_group(g).num_rows for g in range(self.num_row_groups)]
        return np.repeat(np.arange(len(sizes)), sizes)

    def read_groups(self, groups: Sequence[int], columns: list[str] | None = None) -> pa.Table:
        try:
            return self.handle.read_row_groups(list(groups), columns=columns)
        except (OSError, pa.ArrowException) as exc:
            raise FormatError(f"{self.path}: row groups {list(groups)} are unreadable ({exc})") from None

    def decode(self, table: pa.Table) -> list[Sample]:
        return decode_batch(table, self.path, self.media, self.clouds)


class SampleReader:
    """Samples of a data root, filtered by dataset, scene, split and sample id; iterates part by part
    and reads single samples (`read`, `get`) without decoding their neighbours in format_version 2.

    Every sample and cloud table is checked against the SHA-256 its dataset's manifest recorded the first
    time this process opens it (`manifest.verified_sha256`), and a sample id found twice among the parts
    is refused: either raises FormatError naming the files."""

    def __init__(self, root: str | os.PathLike, datasets=None, scenes=None, splits=None, sample_ids=None):
        self.root = Path(root)
        self.parts = find_parts(root, datasets, scenes)
        self.splits = _as_set(splits)
        self.sample_ids = _as_set(sample_ids)
        for part in self.parts:
            part_metadata(part)
        self._reset()

    def _reset(self) -> None:
        self._pid = os.getpid()
        self._open: dict[Path, PartReader] = {}
        self._clouds: dict[Path, CloudIndex] = {}
        self._rows: dict[Path, pa.Table] | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in ("_pid", "_open", "_clouds", "_rows")}  # handles and caches stay in their process

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._reset()

    def part(self, path: Path) -> PartReader:
        """The open part (opened and verified on first use in this process, also after a fork)."""
        path = Path(path)
        if self._pid != os.getpid():
            self._reset()
        if path not in self._open:
            verified_sha256(path)
            if path.parent not in self._clouds:
                self._clouds[path.parent] = CloudIndex(path.parent, verify=True)
            self._open[path] = PartReader(path, self._clouds[path.parent])
        return self._open[path]

    def _id_rows(self) -> dict[Path, pa.Table]:
        """Per part, the `sample_id`, `split` and row group of every row (read once per process); a
        sample id in two rows raises FormatError naming where both are."""
        if self._pid != os.getpid():
            self._reset()
        if self._rows is None:
            rows, seen = {}, {}
            for part in self.parts:
                reader = self.part(part)
                table = reader.read_groups(range(reader.num_row_groups), ["sample_id", "split"])
                rows[part] = table.append_column("group", pa.array(reader.group_of_rows()))
                for sid in table["sample_id"].to_pylist():
                    if sid in seen:
                        raise FormatError(f"{part}: sample {sid} is also in {seen[sid]}: duplicate sample ids (a part copied under another name?)")
                    seen[sid] = part
            self._rows = rows
        return self._rows

    def _filter(self, table: pa.Table) -> pa.Table:
        mask = None
        if self.splits is not None:
            mask = pc.is_in(table["split"], pa.array(sorted(self.splits)))
        if self.sample_ids is not None:
            ids = pc.is_in(table["sample_id"], pa.array(sorted(self.sample_ids)))
            mask = ids if mask is None else pc.and_(mask, ids)
        return table if mask is None else table.filter(mask)

    def _selected(self, part: Path) -> list[tuple[int, str]]:
        """(row group, sample_id) of the selected samples of a part, from its id columns only."""
        table = self._filter(self._id_rows()[part])
        return list(zip(table["group"].to_pylist(), table["sample_id"].to_pylist()))

    def index(self) -> list[tuple[Path, int, str]]:
        """(part, row group, sample_id) for every selected sample, reading only the id columns."""
        return [(part, g, sid) for part in self.parts for g, sid in self._selected(part)]

    def __len__(self) -> int:
        return len(self.index())

    def _chunks(self) -> Iterator[tuple[Path, list[int]]]:
        """Runs of selected row groups of each part, read together."""
        for part in self.parts:
            groups = sorted({g for g, _ in self._selected(part)})
            step = GROUPS_PER_READ if self.part(part).version >= 2 else 1
            yield from ((part, groups[k : k + step]) for k in range(0, len(groups), step))

    def _read_chunk(self, part: Path, groups: list[int]) -> pa.Table:
        return self._filter(self.part(part).read_groups(groups))

    def __iter__(self) -> Iterator[Sample]:
        """Samples in storage order; the next row groups are read in the background while some decode."""
        chunks = list(self._chunks())
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="i2pbench-prefetch") as prefetch:
            pending = prefetch.submit(self._read_chunk, *chunks[0]) if chunks else None
            for k, (part, _) in enumerate(chunks):
                table = pending.result()
                pending = prefetch.submit(self._read_chunk, *chunks[k + 1]) if k + 1 < len(chunks) else None
                if table.num_rows:
                    yield from self.part(part).decode(table)

    def read(self, part: Path, row_group: int, sample_id: str) -> Sample:
        """One sample from a known part and row group (in format_version 2 the group holds only it)."""
        reader = self.part(part)
        table = reader.read_groups([row_group])
        ids = table["sample_id"].to_pylist()
        if sample_id not in ids:
            raise FormatError(f"{part}: sample {sample_id} not found in row group {row_group}")
        return reader.decode(table.slice(ids.index(sample_id), 1))[0]  # a slice: no copy of the media

    def get(self, sample_id: str) -> Sample:
        """One sample by id; NotFoundError naming it (and the closest ids there are) when absent."""
        for part, group, sid in self.index():
            if sid == sample_id:
                return self.read(part, group, sid)
        known = [sid for table in self._id_rows().values() for sid in table["sample_id"].to_pylist()]
        close = difflib.get_close_matches(sample_id, known, n=5, cutoff=0.0) if known else []
        hint = f"; {len(known)} samples there, e.g. {', '.join(close)}" if close else "; there are no samples there"
        raise NotFoundError(f"sample {sample_id} not found under {self.root}{hint}")


def read_samples(root: str | os.PathLike, **filters) -> list[Sample]:
    """All selected samples of a data root as a list (convenience for small sets)."""
    return list(SampleReader(root, **filters))
