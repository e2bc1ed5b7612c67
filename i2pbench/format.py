"""The I2P sample format: the Parquet schemas of both versions, the media encodings and the conventions.

format_version 2 (written): per scene, sample tables `part-NNNNN.parquet` (one row per image sample, one
row group per sample) and cloud tables `clouds-NNNNN.parquet` (one row per cloud, its arrays as
fixed-width little-endian buffers, one row group per cloud); a sample names its cloud by `cloud_id`, so a fragment's cloud is stored once however many images
are paired with it. format_version 1 (read, and migrated by `i2pbench migrate`): one table whose rows
hold their cloud as nested lists. Column names and types are a public contract; see docs/format.md.
"""

from __future__ import annotations

import functools
import io

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .media import ENCODED_MEDIA, MEDIA_COLUMNS, MEDIA_ENCODINGS, PNG_MEDIA, MediaEncoding  # noqa: F401  (the format names them)

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
METADATA_KEY = b"i2pbench"

CONVENTIONS = {
    "units": "metres",
    "pose": "T_cam_from_cloud maps cloud points into the camera frame: X_cam = R @ X_cloud + t",
    "camera": "pinhole, x right, y down, z forward",
    "pixels": "u = column, v = row, origin at the centre of the top-left pixel",
    "depth": "metres = stored value / depth_scale; 0 = missing",
    "seg2d": "16-bit label map, 0 = no segment",
    "seg3d": "segment id per point, -1 = none",
}

EDGE_TYPE = pa.struct([("i", pa.int32()), ("j", pa.int32()), ("iou", pa.float32())])

_IDS = [
    ("sample_id", pa.string()),
    ("dataset", pa.string()),
    ("scene", pa.string()),
    ("sequence", pa.string()),
    ("frame", pa.int32()),
    ("split", pa.string()),
    ("image", pa.binary()),
    ("image_width", pa.int32()),
    ("image_height", pa.int32()),
    ("depth", pa.binary()),
    ("depth_scale", pa.float32()),
    ("intrinsics", pa.list_(pa.float64(), 9)),
]
_GT = [
    ("T_cam_from_cloud", pa.list_(pa.float64(), 16)),
    ("overlap", pa.float32()),
    ("seg2d", pa.binary()),
]

SAMPLE_SCHEMA_V1 = pa.schema(
    [
        *_IDS,
        ("points", pa.list_(pa.list_(pa.float32(), 3))),
        ("colors", pa.list_(pa.list_(pa.uint8(), 3))),
        *_GT,
        ("seg3d", pa.list_(pa.int32())),
        ("edges", pa.list_(EDGE_TYPE)),
        ("source", pa.string()),
    ]
)

# format_version 2: the sample table names its cloud; the cloud table holds one row per cloud.
SAMPLE_SCHEMA = pa.schema([*_IDS, ("cloud_id", pa.string()), *_GT, ("edges", pa.list_(EDGE_TYPE)), ("source", pa.string())])
CLOUD_SCHEMA = pa.schema(
    [
        ("cloud_id", pa.string()),
        ("n_points", pa.int32()),
        ("points", pa.binary()),  # N x 3 float32, little-endian, C order (x0 y0 z0 x1 ...)
        ("colors", pa.binary()),  # N x 3 uint8 RGB
        ("seg3d", pa.binary()),  # N int32 little-endian, or null
    ]
)
CLOUD_ARRAYS = {"points": ((3,), np.dtype("<f4")), "colors": ((3,), np.dtype("u1")), "seg3d": ((), np.dtype("<i4"))}
SCHEMAS = {1: SAMPLE_SCHEMA_V1, 2: SAMPLE_SCHEMA}

SPLITS = ("train", "val", "test")
PART_GLOB, CLOUD_GLOB = "part-*.parquet", "clouds-*.parquet"



def name_problem(name: str) -> str | None:
    """Why `name` cannot be a dataset, scene or sequence name (each becomes a folder and a part of the
    sample id), or None: it must be non-empty, not `.` or `..`, and hold no path separator or NUL."""
    if not name:
        return "is empty"
    if name in (".", ".."):
        return "is a relative folder reference"
    if any(c in name for c in ("/", "\\", "\0")):
        return "holds a path separator"
    return None


def sample_id(dataset: str, scene: str, sequence: str, frame: int) -> str:
    """The unique id `dataset/scene/sequence/frame` of a sample."""
    return f"{dataset}/{scene}/{sequence}/{int(frame)}"


@functools.cache
def leaf_paths(schema: pa.Schema) -> tuple[str, ...]:
    """The Parquet leaf column paths of an Arrow schema (e.g. `intrinsics.list.element`)."""
    buffer = io.BytesIO()
    pq.write_table(schema.empty_table(), buffer)
    leaves = pq.ParquetFile(io.BytesIO(buffer.getvalue())).schema
    return tuple(leaves.column(k).path for k in range(len(leaves)))


def sample_compression(media: MediaEncoding) -> dict[str, str]:
    """Per-leaf Parquet compression of a sample table: media by their encoding, the rest zstd (Arrow's
    zstd level is 1)."""
    codecs = {}
    for path in leaf_paths(SAMPLE_SCHEMA):
        top = path.split(".")[0]
        codecs[path] = MEDIA_ENCODINGS[media.of(top)] if top in MEDIA_COLUMNS else "ZSTD"
    return codecs
