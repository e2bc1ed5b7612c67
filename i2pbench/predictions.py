"""The predictions file (format_version 1): what a method answers for each sample, on Parquet.

Columns: `sample_id` string; `pixels` list<fixed_size_list<float32, 2>> (u, v in stored-image pixels);
`points` list<fixed_size_list<float32, 3>> (cloud frame, stored units); optional `scores` list<float32>;
optional `T_cam_from_cloud` fixed_size_list<float64, 16> (row-major; absent or null -> the pose is
estimated from the correspondences); optional `runtime_s` float64. Schema metadata under the key
`i2pbench` holds `format_version` and free-form producer information.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .arrow_codec import fixed_list, nested_list, split_fixed, split_list
from .format import METADATA_KEY

PREDICTIONS_FORMAT_VERSION = 1

PREDICTIONS_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("pixels", pa.list_(pa.list_(pa.float32(), 2))),
        ("points", pa.list_(pa.list_(pa.float32(), 3))),
        ("scores", pa.list_(pa.float32())),
        ("T_cam_from_cloud", pa.list_(pa.float64(), 16)),
        ("runtime_s", pa.float64()),
    ]
)
REQUIRED_COLUMNS = ("sample_id", "pixels", "points")


class PredictionsError(ValueError):
    """A predictions file does not follow the format; the message names the file, column or sample."""


@dataclass
class Prediction:
    """One method's answer for one sample: correspondences, optional scores, pose and runtime."""

    sample_id: str
    pixels: np.ndarray  # Nx2 float32 (u, v)
    points: np.ndarray  # Nx3 float32, cloud frame
    scores: np.ndarray | None = None  # N float32
    T_cam_from_cloud: np.ndarray | None = None  # 4x4 float64
    runtime_s: float | None = None

    def __post_init__(self) -> None:
        self.pixels = np.asarray(self.pixels, np.float32).reshape(-1, 2)
        self.points = np.asarray(self.points, np.float32).reshape(-1, 3)
        if self.scores is not None:
            self.scores = np.asarray(self.scores, np.float32).reshape(-1)
        if self.T_cam_from_cloud is not None:
            self.T_cam_from_cloud = np.asarray(self.T_cam_from_cloud, np.float64).reshape(4, 4)
        check_prediction(self)


def check_prediction(pred: Prediction, where: str = "") -> None:
    """Raise PredictionsError naming the sample when lengths disagree or values are not finite."""
    where = f"{where}: " if where else ""
    n = len(pred.pixels)
    if len(pred.points) != n:
        raise PredictionsError(f"{where}sample {pred.sample_id}: {n} pixels but {len(pred.points)} points")
    if pred.scores is not None and len(pred.scores) != n:
        raise PredictionsError(f"{where}sample {pred.sample_id}: {len(pred.scores)} scores for {n} correspondences")
    if not (np.isfinite(pred.pixels).all() and np.isfinite(pred.points).all()):
        raise PredictionsError(f"{where}sample {pred.sample_id}: non-finite pixels or points")
    if pred.T_cam_from_cloud is not None and not np.isfinite(pred.T_cam_from_cloud).all():
        raise PredictionsError(f"{where}sample {pred.sample_id}: non-finite T_cam_from_cloud")


def predictions_table(predictions: Iterable[Prediction], metadata: dict[str, Any] | None = None) -> pa.Table:
    """An Arrow table with PREDICTIONS_SCHEMA (all six columns; absent optionals are null)."""
    preds = list(predictions)
    columns = [
        pa.array([p.sample_id for p in preds], pa.string()),
        nested_list([p.pixels for p in preds], PREDICTIONS_SCHEMA.field("pixels").type),
        nested_list([p.points for p in preds], PREDICTIONS_SCHEMA.field("points").type),
        nested_list([p.scores for p in preds], PREDICTIONS_SCHEMA.field("scores").type),
        _pose_column([p.T_cam_from_cloud for p in preds]),
        pa.array([p.runtime_s for p in preds], pa.float64()),
    ]
    meta = {"format_version": PREDICTIONS_FORMAT_VERSION, **(metadata or {})}
    schema = PREDICTIONS_SCHEMA.with_metadata({METADATA_KEY: json.dumps(meta, sort_keys=True, default=str).encode()})
    return pa.Table.from_arrays(columns, schema=schema)


def _pose_column(poses: list[np.ndarray | None]) -> pa.Array:
    type_ = PREDICTIONS_SCHEMA.field("T_cam_from_cloud").type
    filled = [np.full(16, np.nan) if T is None else T.reshape(16) for T in poses]
    column = fixed_list(filled, type_)
    if all(T is not None for T in poses):
        return column
    valid = pa.array([T is not None for T in poses], pa.bool_())
    return pa.FixedSizeListArray.from_arrays(column.values, type_.list_size, mask=pc.invert(valid))


def write_predictions(path: str | os.PathLike, predictions: Iterable[Prediction], metadata: dict[str, Any] | None = None) -> Path:
    """Write a predictions file atomically (temporary file, then rename). `metadata` (e.g. method name and
    config) is stored in the schema metadata next to format_version. Duplicate sample ids are an error."""
    path = Path(path)
    preds = list(predictions)
    seen: set[str] = set()
    for p in preds:
        if p.sample_id in seen:
            raise PredictionsError(f"{path}: sample {p.sample_id} appears twice")
        seen.add(p.sample_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(predictions_table(preds, metadata), tmp, compression="zstd")
    os.replace(tmp, path)
    return path


def _checked_columns(table: pa.Table, path: Path) -> pa.Table:
    names = table.schema.names
    unknown = [n for n in names if n not in PREDICTIONS_SCHEMA.names]
    if unknown:
        raise PredictionsError(f"{path}: unknown column(s) {unknown}; allowed: {PREDICTIONS_SCHEMA.names}")
    missing = [n for n in REQUIRED_COLUMNS if n not in names]
    if missing:
        raise PredictionsError(f"{path}: missing required column(s) {missing}")
    for name in names:
        expected = PREDICTIONS_SCHEMA.field(name).type
        found = table.schema.field(name).type
        if found == expected:
            continue
        try:  # numeric widening/narrowing (e.g. float64 pixels) is accepted; anything else is an error
            table = table.set_column(names.index(name), name, table[name].cast(expected))
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError):
            hint = _bad_entry(table, name)
            raise PredictionsError(f"{path}: column '{name}' has type {found}, expected {expected}{hint}") from None
    return table


def _bad_entry(table: pa.Table, name: str) -> str:
    """' (sample ...: ...)' naming the first row of a nested pixels/points column whose entries are not
    (u, v) pairs or (x, y, z) triples; '' when the column is not nested that way or no row is at fault."""
    width = {"pixels": 2, "points": 3}.get(name)
    column = table[name].combine_chunks()
    if width is None or not pa.types.is_list(column.type) or not pa.types.is_list(column.type.value_type):
        return ""
    lengths = pc.list_value_length(column.flatten()).to_numpy(zero_copy_only=False)
    bad = np.nonzero(lengths != width)[0]
    if not len(bad):
        return ""
    offsets = column.offsets.to_numpy() - column.offsets[0].as_py()
    row = int(np.searchsorted(offsets, bad[0], side="right") - 1)
    return f" (sample {table['sample_id'][row]}: an entry of length {lengths[bad[0]]}, expected {width})"


def read_predictions(path: str | os.PathLike) -> dict[str, Prediction]:
    """All predictions of a file by sample id; raises PredictionsError naming the file, column or sample."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise PredictionsError(f"{path}: no such predictions file") from None
    except (OSError, pa.ArrowException) as exc:
        raise PredictionsError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    if raw is not None:
        version = json.loads(raw).get("format_version")
        if version != PREDICTIONS_FORMAT_VERSION:
            raise PredictionsError(f"{path}: predictions format_version {version}, this reader reads {PREDICTIONS_FORMAT_VERSION}")
    table = _checked_columns(table, path)
    ids = table["sample_id"].to_pylist()
    n = len(ids)
    for k, sid in enumerate(ids):
        if sid is None:
            raise PredictionsError(f"{path}: row {k} has a null sample_id")
    pixels = split_list(table["pixels"], (2,))
    points = split_list(table["points"], (3,))
    scores = split_list(table["scores"]) if "scores" in table.schema.names else [None] * n
    poses: list[np.ndarray | None] = [None] * n
    if "T_cam_from_cloud" in table.schema.names:
        column = table["T_cam_from_cloud"]
        if column.null_count:
            poses = [None if T is None else np.asarray(T, np.float64).reshape(4, 4) for T in column.to_pylist()]
        else:
            poses = list(split_fixed(column, (4, 4)))
    runtimes = table["runtime_s"].to_pylist() if "runtime_s" in table.schema.names else [None] * n
    out: dict[str, Prediction] = {}
    for k, sid in enumerate(ids):
        if sid in out:
            raise PredictionsError(f"{path}: sample {sid} appears twice")
        if pixels[k] is None or points[k] is None:
            raise PredictionsError(f"{path}: sample {sid}: null pixels or points (use empty lists for no correspondences)")
        try:
            out[sid] = Prediction(sid, pixels[k], points[k], scores[k], poses[k], runtimes[k])
        except PredictionsError as exc:
            raise PredictionsError(f"{path}: {exc}") from None
    return out
