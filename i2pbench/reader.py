"""Reading I2P datasets: discover parts under a data root, filter, decode rows into `Sample`s."""

from __future__ import annotations

import functools
import json
import os
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from . import imageio
from .errors import FormatError, NotFoundError
from .arrow_codec import split_fixed, split_list, split_struct_list
from .format import FORMAT_VERSION, METADATA_KEY, SAMPLE_SCHEMA
from .sample import EDGE_DTYPE, Sample


def _as_set(value: str | Iterable[str] | None) -> set[str] | None:
    if value is None:
        return None
    return {value} if isinstance(value, str) else set(value)


def part_metadata(path: Path) -> dict[str, Any]:
    """The `i2pbench` schema metadata of a part; raises FormatError when absent or of another version."""
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as exc:
        raise FormatError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise FormatError(f"{path}: no '{METADATA_KEY.decode()}' schema metadata")
    meta = json.loads(raw)
    if meta.get("format_version") != FORMAT_VERSION:
        raise FormatError(f"{path}: format_version {meta.get('format_version')}, this reader reads {FORMAT_VERSION}")
    missing = [f.name for f in SAMPLE_SCHEMA if f.name not in schema.names]
    if missing:
        raise FormatError(f"{path}: missing columns {missing}")
    return meta


def find_parts(root: str | os.PathLike, datasets=None, scenes=None) -> list[Path]:
    """Part files under a data root (`<dataset>/<scene>/part-*.parquet`), filtered by dataset and scene."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.exists():
        raise NotFoundError(f"{root}: no such data root")
    datasets, scenes = _as_set(datasets), _as_set(scenes)
    parts = []
    for path in sorted(root.glob("*/*/part-*.parquet")):
        dataset, scene = path.parts[-3], path.parts[-2]
        if datasets is not None and dataset not in datasets:
            continue
        if scenes is not None and scene not in scenes and f"{dataset}/{scene}" not in scenes:
            continue
        parts.append(path)
    return parts


@functools.cache
def _decode_pool() -> ThreadPoolExecutor:
    """Threads for PNG decoding (OpenCV releases the GIL, so samples decode in parallel)."""
    return ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="i2pbench-decode")


def _decode_media(image: bytes, depth: bytes | None, seg2d: bytes | None):
    """Decoded (image, depth, seg2d) of one row, or the ImageDecodeError that stopped it."""
    try:
        return (
            imageio.decode_rgb(image),
            None if depth is None else imageio.decode_gray16(depth),
            None if seg2d is None else imageio.decode_gray16(seg2d),
        )
    except imageio.ImageDecodeError as exc:
        return exc


def decode_batch(batch: pa.RecordBatch | pa.Table, path: Path | str = "<memory>") -> list[Sample]:
    """Decode Arrow rows with SAMPLE_SCHEMA into samples, checking array lengths."""
    col = {name: batch.column(name) for name in batch.schema.names}
    ids = col["sample_id"].to_pylist()
    n = len(ids)
    K = split_fixed(col["intrinsics"], (3, 3))
    T = split_fixed(col["T_cam_from_cloud"], (4, 4))
    points = split_list(col["points"], (3,))
    colors = split_list(col["colors"], (3,))
    seg3d = split_list(col["seg3d"])
    edges = split_struct_list(col["edges"], EDGE_DTYPE)
    plain = {name: col[name].to_pylist() for name in ("dataset", "scene", "sequence", "frame", "split", "image_width", "image_height", "depth_scale", "overlap", "source")}
    media = list(_decode_pool().map(_decode_media, col["image"].to_pylist(), col["depth"].to_pylist(), col["seg2d"].to_pylist()))
    samples = []
    for k in range(n):
        sid = ids[k]
        where = f"{path}: sample {sid}"
        if isinstance(media[k], imageio.ImageDecodeError):
            raise FormatError(f"{where}: {media[k]}")
        image, depth, seg2d = media[k]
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
        if points[k] is None or colors[k] is None:
            raise FormatError(f"{where}: points or colors are null")
        if len(colors[k]) != len(points[k]):
            raise FormatError(f"{where}: {len(colors[k])} colours for {len(points[k])} points")
        if seg3d[k] is not None and len(seg3d[k]) != len(points[k]):
            raise FormatError(f"{where}: {len(seg3d[k])} seg3d ids for {len(points[k])} points")
        samples.append(
            Sample(
                dataset=plain["dataset"][k],
                scene=plain["scene"][k],
                sequence=plain["sequence"][k],
                frame=plain["frame"][k],
                split=plain["split"][k],
                image=image,
                intrinsics=K[k],
                points=points[k],
                colors=colors[k],
                T_cam_from_cloud=T[k],
                depth=depth,
                depth_scale=plain["depth_scale"][k],
                overlap=plain["overlap"][k],
                seg2d=seg2d,
                seg3d=seg3d[k],
                edges=edges[k],
                source=source,
            )
        )
        if samples[-1].sample_id != sid:
            raise FormatError(f"{where}: sample_id does not match dataset/scene/sequence/frame ({samples[-1].sample_id})")
    return samples


class SampleReader:
    """Samples of a data root, filtered by dataset, scene, split and sample id; iterates part by part."""

    def __init__(self, root: str | os.PathLike, datasets=None, scenes=None, splits=None, sample_ids=None):
        self.root = Path(root)
        self.parts = find_parts(root, datasets, scenes)
        self.splits = _as_set(splits)
        self.sample_ids = _as_set(sample_ids)
        for part in self.parts:
            part_metadata(part)

    def _filter(self, table: pa.Table) -> pa.Table:
        mask = None
        if self.splits is not None:
            mask = pc.is_in(table["split"], pa.array(sorted(self.splits)))
        if self.sample_ids is not None:
            ids = pc.is_in(table["sample_id"], pa.array(sorted(self.sample_ids)))
            mask = ids if mask is None else pc.and_(mask, ids)
        return table if mask is None else table.filter(mask)

    def index(self) -> list[tuple[Path, int, str]]:
        """(part, row group, sample_id) for every selected sample, reading only the id columns."""
        out = []
        for part in self.parts:
            handle = pq.ParquetFile(part)
            for g in range(handle.num_row_groups):
                table = self._filter(handle.read_row_group(g, columns=["sample_id", "split"]))
                out.extend((part, g, sid) for sid in table["sample_id"].to_pylist())
        return out

    def __len__(self) -> int:
        return len(self.index())

    def _read_group(self, part: Path, group: int) -> pa.Table:
        try:
            return self._filter(pq.ParquetFile(part).read_row_group(group))
        except (OSError, pa.ArrowException) as exc:
            raise FormatError(f"{part}: row group {group} is unreadable ({exc})") from None

    def _groups(self) -> Iterator[tuple[Path, int]]:
        for part in self.parts:
            try:
                groups = pq.ParquetFile(part).num_row_groups
            except (OSError, pa.ArrowException) as exc:
                raise FormatError(f"{part}: not a readable Parquet file ({exc})") from None
            yield from ((part, g) for g in range(groups))

    def __iter__(self) -> Iterator[Sample]:
        """Samples in storage order; the next row group is read in the background while one decodes."""
        groups = list(self._groups())
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="i2pbench-prefetch") as prefetch:
            pending = prefetch.submit(self._read_group, *groups[0]) if groups else None
            for k, (part, _) in enumerate(groups):
                table = pending.result()
                pending = prefetch.submit(self._read_group, *groups[k + 1]) if k + 1 < len(groups) else None
                if table.num_rows:
                    yield from decode_batch(table, part)

    def read(self, part: Path, row_group: int, sample_id: str) -> Sample:
        """One sample from a known part and row group."""
        table = pq.ParquetFile(part).read_row_group(row_group)
        table = table.filter(pc.equal(table["sample_id"], sample_id))
        if table.num_rows != 1:
            raise FormatError(f"{part}: sample {sample_id} not found in row group {row_group}")
        return decode_batch(table, part)[0]

    def get(self, sample_id: str) -> Sample:
        """One sample by id; raises KeyError naming it when absent."""
        for part, group, sid in self.index():
            if sid == sample_id:
                return self.read(part, group, sid)
        raise NotFoundError(f"sample {sample_id} not found under {self.root}")


def read_samples(root: str | os.PathLike, **filters) -> list[Sample]:
    """All selected samples of a data root as a list (convenience for small sets)."""
    return list(SampleReader(root, **filters))
