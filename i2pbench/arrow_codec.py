"""Vectorised conversion between lists of per-sample numpy arrays and nested Arrow columns."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa


def _offsets(lengths: Sequence[int]) -> pa.Array:
    offsets = np.zeros(len(lengths) + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.array(offsets, pa.int32())


def _validity(arrays: Sequence[np.ndarray | None]) -> pa.Array | None:
    if all(a is not None for a in arrays):
        return None
    return pa.array([a is not None for a in arrays], pa.bool_())


def nested_list(arrays: Sequence[np.ndarray | None], type_: pa.DataType) -> pa.Array:
    """A list<...> column from per-row numpy arrays (None = null row), built without Python loops per element."""
    value_type = type_.value_type
    present = [a for a in arrays if a is not None]
    lengths = [0 if a is None else len(a) for a in arrays]
    if pa.types.is_fixed_size_list(value_type):
        width = value_type.list_size
        flat = np.concatenate([a.reshape(-1) for a in present]) if present else np.empty(0)
        flat = pa.array(flat.astype(value_type.value_type.to_pandas_dtype(), copy=False), value_type.value_type)
        values = pa.FixedSizeListArray.from_arrays(flat, width)
    elif pa.types.is_struct(value_type):
        merged = np.concatenate(present) if present else np.empty(0, dtype=[(f.name, f.type.to_pandas_dtype()) for f in value_type])
        values = pa.StructArray.from_arrays(
            [pa.array(merged[f.name], f.type) for f in value_type], fields=list(value_type)
        )
    else:
        flat = np.concatenate(present) if present else np.empty(0)
        values = pa.array(flat.astype(value_type.to_pandas_dtype(), copy=False), value_type)
    mask = _validity(arrays)
    return pa.ListArray.from_arrays(_offsets(lengths), values, type=type_, mask=None if mask is None else pa.compute.invert(mask))


def binary_column(values: Sequence[object | None]) -> pa.ChunkedArray:
    """A binary column over the given bytes-like values (bytes, C-contiguous numpy arrays) without copying
    them: one single-row chunk per value (a Parquet writer with one row per row group cuts the column
    there anyway)."""
    chunks = []
    for value in values:
        if value is None:
            chunks.append(pa.nulls(1, pa.binary()))
        else:
            data = pa.py_buffer(value)
            offsets = pa.py_buffer(np.array([0, data.size], np.int32))
            chunks.append(pa.Array.from_buffers(pa.binary(), 1, [None, offsets, data]))
    return pa.chunked_array(chunks, pa.binary())


def fixed_list(arrays: Sequence[np.ndarray], type_: pa.DataType) -> pa.Array:
    """A fixed_size_list<...> column from per-row flat arrays of equal length."""
    flat = np.concatenate([np.asarray(a).reshape(-1) for a in arrays]) if arrays else np.empty(0)
    values = pa.array(flat.astype(type_.value_type.to_pandas_dtype(), copy=False), type_.value_type)
    return pa.FixedSizeListArray.from_arrays(values, type_.list_size)


def split_list(column: pa.Array, row_shape: tuple[int, ...] = ()) -> list[np.ndarray | None]:
    """Per-row numpy arrays of a list<primitive | fixed_size_list<primitive>> column (None for null rows)."""
    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    offsets = column.offsets.to_numpy()
    offsets = offsets - offsets[0]
    values = column.flatten()
    if pa.types.is_fixed_size_list(values.type):
        values = values.flatten()
    flat = values.to_numpy(zero_copy_only=False)
    width = int(np.prod(row_shape)) if row_shape else 1
    valid = column.is_valid().to_numpy(zero_copy_only=False)
    out: list[np.ndarray | None] = []
    for k in range(len(column)):
        if not valid[k]:
            out.append(None)
            continue
        chunk = flat[offsets[k] * width : offsets[k + 1] * width]
        out.append(chunk.reshape((-1, *row_shape)) if row_shape else chunk)
    return out


def split_struct_list(column: pa.Array, dtype: np.dtype) -> list[np.ndarray | None]:
    """Per-row structured numpy arrays of a list<struct> column (None for null rows)."""
    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    offsets = column.offsets.to_numpy()
    offsets = offsets - offsets[0]
    values = column.flatten()
    merged = np.empty(len(values), dtype)
    for name in dtype.names:
        merged[name] = values.field(name).to_numpy(zero_copy_only=False)
    valid = column.is_valid().to_numpy(zero_copy_only=False)
    return [merged[offsets[k] : offsets[k + 1]] if valid[k] else None for k in range(len(column))]


def split_fixed(column: pa.Array, shape: tuple[int, ...]) -> np.ndarray:
    """All rows of a fixed_size_list column as one (rows, *shape) array."""
    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    return column.flatten().to_numpy(zero_copy_only=False).reshape((len(column), *shape))
