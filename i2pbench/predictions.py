"""The predictions file (format_version 1): what a method answers for each sample, on Parquet.

Columns: `sample_id` string; `pixels` list<fixed_size_list<float32, 2>> (u, v in stored-image pixels);
`points` list<fixed_size_list<float32, 3>> (cloud frame, stored units); optional `scores` list<float32>;
optional `T_cam_from_cloud` fixed_size_list<float64, 16> (row-major; absent or null -> the pose is
estimated from the correspondences); optional `runtime_s` float64 (the method's seconds); optional
`timings` string (JSON object: the method's own stages -> seconds); optional `status` string (`ok`, or
why there is no answer: `method_error`, `missing`, `timeout`; absent = `ok`) and `message` string.
The benchmark runner stores each job's raw output in this format (`i2pbench.runfiles`), so scoring can
be redone without calling the method. Schema metadata under the key `i2pbench` holds `format_version`
and free-form producer information.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .errors import PredictionsError
from .arrow_codec import fixed_list, nested_list, split_fixed, split_list, split_struct_list
from .format import EDGE_TYPE, METADATA_KEY
from .sample import EDGE_DTYPE

PREDICTIONS_FORMAT_VERSION = 1

PREDICTIONS_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("pixels", pa.list_(pa.list_(pa.float32(), 2))),
        ("points", pa.list_(pa.list_(pa.float32(), 3))),
        ("scores", pa.list_(pa.float32())),
        ("T_cam_from_cloud", pa.list_(pa.float64(), 16)),
        ("runtime_s", pa.float64()),
        ("timings", pa.string()),
        ("status", pa.string()),
        ("message", pa.string()),
        ("edges", pa.list_(EDGE_TYPE)),
    ]
)
# Why a sample has no answer (a failed registration when scored).
ANSWER_STATUSES = {
    "ok": "the method answered",
    "method_error": "the method raised on this sample",
    "missing": "the method (or predictions file) has no answer for this sample",
    "timeout": "the method took longer than the protocol's per-sample time limit",
}
REQUIRED_COLUMNS = ("sample_id", "pixels", "points")


@dataclass
class Prediction:
    """One method's answer for one sample.

    `pixels` (N,2: u = column, v = row in stored-image pixels) and `points` (N,3, cloud frame) are the
    2D-3D correspondences, `scores` (N,) their confidences; `T_cam_from_cloud` is the method's own pose,
    or None to let the scorer estimate it from the correspondences. `runtime_s`, when set, replaces the
    runner's wall-clock measure of the method; `timings` maps the method's own stages to seconds.
    `edges` (structured `EDGE_DTYPE`: seg2d id i, seg3d id j, score iou), when set, are the method's
    predicted heterogeneous edges in the sample's segment ids (scored as edge precision).
    Shapes are checked, never reinterpreted: pixels must be (N, 2), points (N, 3) (an empty array of any
    shape means no correspondences), scores (N,), the pose 4x4; values finite, times >= 0.
    """

    sample_id: str
    pixels: np.ndarray
    points: np.ndarray
    scores: np.ndarray | None = None
    T_cam_from_cloud: np.ndarray | None = None
    runtime_s: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    edges: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.pixels = _shaped(self.pixels, 2, np.float32, self.sample_id, "pixels")
        self.points = _shaped(self.points, 3, np.float32, self.sample_id, "points")
        if self.scores is not None:
            self.scores = np.asarray(self.scores, np.float32)
            if self.scores.ndim != 1 and self.scores.size:
                raise PredictionsError(f"sample {self.sample_id}: scores have shape {self.scores.shape}, expected (N,)")
            self.scores = self.scores.reshape(-1)
        if self.T_cam_from_cloud is not None:
            self.T_cam_from_cloud = np.asarray(self.T_cam_from_cloud, np.float64)
            if self.T_cam_from_cloud.shape not in ((4, 4), (16,)):
                raise PredictionsError(f"sample {self.sample_id}: T_cam_from_cloud has shape {self.T_cam_from_cloud.shape}, expected (4, 4)")
            self.T_cam_from_cloud = self.T_cam_from_cloud.reshape(4, 4)
        if self.edges is not None:
            self.edges = _edge_array(self.edges, self.sample_id)
        if self.status not in ANSWER_STATUSES:
            raise PredictionsError(f"sample {self.sample_id}: status {self.status!r} is not one of {sorted(ANSWER_STATUSES)}")
        check_prediction(self)


def _shaped(values, width: int, dtype, sample_id: str, name: str) -> np.ndarray:
    """`values` as an (N, width) array; an empty one of any shape is (0, width); any other shape is an error."""
    array = np.asarray(values, dtype)
    if array.size == 0:
        return array.reshape(0, width)
    if array.ndim != 2 or array.shape[1] != width:
        raise PredictionsError(f"sample {sample_id}: {name} have shape {array.shape}, expected (N, {width})")
    return array


def _edge_array(values, sample_id: str) -> np.ndarray:
    """`values` as a 1-D `EDGE_DTYPE` array (fields i, j, iou) with finite scores."""
    array = np.asarray(values)
    if array.ndim != 1 or array.dtype.names is None or not {"i", "j", "iou"} <= set(array.dtype.names):
        raise PredictionsError(f"sample {sample_id}: edges must be a 1-D structured array with fields i, j, iou (i2pbench.sample.EDGE_DTYPE), got {array.dtype} of shape {array.shape}")
    edges = np.empty(len(array), EDGE_DTYPE)
    for name in EDGE_DTYPE.names:
        edges[name] = array[name]
    if not np.isfinite(edges["iou"]).all():
        raise PredictionsError(f"sample {sample_id}: non-finite edge scores")
    return edges


def _check_seconds(value: float | None, what: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not np.isfinite(value) or value < 0):
        raise PredictionsError(f"{what} is {value!r}, expected seconds >= 0")


def check_prediction(pred: Prediction, where: str = "") -> None:
    """Raise PredictionsError naming the sample when lengths disagree, values are not finite or a time is
    negative or not a number."""
    where = f"{where}: " if where else ""
    _check_seconds(pred.runtime_s, f"{where}sample {pred.sample_id}: runtime_s")
    for stage, seconds in pred.timings.items():
        _check_seconds(seconds, f"{where}sample {pred.sample_id}: timing '{stage}'")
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
    """An Arrow table with PREDICTIONS_SCHEMA (every column; absent optionals are null)."""
    preds = list(predictions)
    columns = [
        pa.array([p.sample_id for p in preds], pa.string()),
        nested_list([p.pixels for p in preds], PREDICTIONS_SCHEMA.field("pixels").type),
        nested_list([p.points for p in preds], PREDICTIONS_SCHEMA.field("points").type),
        nested_list([p.scores for p in preds], PREDICTIONS_SCHEMA.field("scores").type),
        _pose_column([p.T_cam_from_cloud for p in preds]),
        pa.array([p.runtime_s for p in preds], pa.float64()),
        pa.array([json.dumps(p.timings, sort_keys=True) for p in preds], pa.string()),
        pa.array([p.status for p in preds], pa.string()),
        pa.array([p.message for p in preds], pa.string()),
        nested_list([p.edges for p in preds], PREDICTIONS_SCHEMA.field("edges").type),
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
    edges = split_struct_list(table["edges"], EDGE_DTYPE) if "edges" in table.schema.names else [None] * n
    optional = {name: table[name].to_pylist() if name in table.schema.names else [None] * n for name in ("runtime_s", "timings", "status", "message")}
    out: dict[str, Prediction] = {}
    for k, sid in enumerate(ids):
        if sid in out:
            raise PredictionsError(f"{path}: sample {sid} appears twice")
        if pixels[k] is None or points[k] is None:
            raise PredictionsError(f"{path}: sample {sid}: null pixels or points (use empty lists for no correspondences)")
        try:
            timings = json.loads(optional["timings"][k]) if optional["timings"][k] else {}
            if not isinstance(timings, dict):
                raise PredictionsError(f"sample {sid}: timings is not a JSON object")
            out[sid] = Prediction(sid, pixels[k], points[k], scores[k], poses[k], optional["runtime_s"][k], timings, optional["status"][k] or "ok", optional["message"][k] or "", edges[k])
        except json.JSONDecodeError as exc:
            raise PredictionsError(f"{path}: sample {sid}: timings is not JSON ({exc})") from None
        except PredictionsError as exc:
            raise PredictionsError(f"{path}: {exc}") from None
    return out
