"""The I2P sample format (format_version 1): the Parquet schema and the conventions it encodes.

One row is one image-to-point-cloud sample. Column names and types are a public contract.
"""

from __future__ import annotations

import functools
import io

import pyarrow as pa
import pyarrow.parquet as pq

FORMAT_VERSION = 1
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

SAMPLE_SCHEMA = pa.schema(
    [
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
        ("points", pa.list_(pa.list_(pa.float32(), 3))),
        ("colors", pa.list_(pa.list_(pa.uint8(), 3))),
        ("T_cam_from_cloud", pa.list_(pa.float64(), 16)),
        ("overlap", pa.float32()),
        ("seg2d", pa.binary()),
        ("seg3d", pa.list_(pa.int32())),
        ("edges", pa.list_(EDGE_TYPE)),
        ("source", pa.string()),
    ]
)

# Columns that hold already-encoded media: written without Parquet compression.
MEDIA_COLUMNS = ("image", "depth", "seg2d")
SPLITS = ("train", "val", "test")


def sample_id(dataset: str, scene: str, sequence: str, frame: int) -> str:
    """The unique id `dataset/scene/sequence/frame` of a sample."""
    return f"{dataset}/{scene}/{sequence}/{int(frame)}"


@functools.cache
def column_compression() -> dict[str, str]:
    """Per-leaf-column Parquet compression: media stored as is, everything else zstd."""
    buffer = io.BytesIO()
    pq.write_table(SAMPLE_SCHEMA.empty_table(), buffer)
    leaves = pq.ParquetFile(io.BytesIO(buffer.getvalue())).schema
    paths = [leaves.column(k).path for k in range(len(leaves))]
    return {path: ("NONE" if path.split(".")[0] in MEDIA_COLUMNS else "ZSTD") for path in paths}
