"""Reading and writing ScanNet's `.sens` RGB-D stream files (format version 4), frame by frame.

Layout (little-endian): version uint32 (= 4); sensor name (uint64 length + bytes); 4x4 float32
intrinsic_color, extrinsic_color, intrinsic_depth, extrinsic_depth; colour compression int32
(0 raw, 1 png, 2 jpeg); depth compression int32 (0 raw_ushort, 1 zlib_ushort); colour width, height,
depth width, height (uint32); depth shift float32 (raw units per metre, 1000); frame count uint64.
Each frame: 4x4 float32 camera_to_world, timestamp_color uint64, timestamp_depth uint64, colour size
uint64, depth size uint64, the colour bytes, the depth bytes (uint16 row-major once decompressed).
Anything after the last frame (IMU records in some files) is ignored. Files run to gigabytes, so
`index_sens` lists the frames by seeking past their blobs and `read_sens_frame` reads one at a time.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from i2pbench import imageio

SENS_VERSION = 4
COLOR_COMPRESSION = {0: "raw", 1: "png", 2: "jpeg"}
DEPTH_COMPRESSION = {0: "raw_ushort", 1: "zlib_ushort"}
_HEAD = struct.Struct("<iiIIIIfQ")  # compressions, colour w/h, depth w/h, depth shift, frame count
_FRAME_HEAD = struct.Struct("<16fQQQQ")  # pose, timestamps, colour and depth sizes


class SensFormatError(ValueError):
    """A .sens file that cannot be read; the message names the file and, when it applies, the frame."""


@dataclass
class SensHeader:
    """The calibration and stream description at the start of a .sens file."""

    intrinsic_color: np.ndarray  # 4x4
    intrinsic_depth: np.ndarray  # 4x4
    color_width: int
    color_height: int
    depth_width: int
    depth_height: int
    extrinsic_color: np.ndarray = field(default_factory=lambda: np.eye(4))
    extrinsic_depth: np.ndarray = field(default_factory=lambda: np.eye(4))
    sensor_name: str = "StructureSensor"
    color_compression: str = "jpeg"
    depth_compression: str = "zlib_ushort"
    depth_shift: float = 1000.0
    num_frames: int = 0
    version: int = SENS_VERSION


@dataclass
class SensFrame:
    """One frame, still encoded: call `color()` / `depth_raw()` to decode."""

    index: int
    camera_to_world: np.ndarray  # 4x4 float64 (may hold -inf where tracking failed)
    timestamp_color: int
    timestamp_depth: int
    color_bytes: bytes
    depth_bytes: bytes
    header: SensHeader

    def color(self) -> np.ndarray:
        """HxWx3 uint8 RGB."""
        h = self.header
        if h.color_compression == "raw":
            return _raw_array(self.color_bytes, np.uint8, (h.color_height, h.color_width, 3), self.index, "colour")
        try:
            return imageio.decode_rgb(self.color_bytes)
        except imageio.ImageDecodeError as exc:
            raise SensFormatError(f"frame {self.index}: colour {exc}") from None

    def depth_raw(self) -> np.ndarray:
        """HxW uint16 depth in raw units (metres = value / depth_shift, 0 = missing)."""
        h = self.header
        data = self.depth_bytes
        if h.depth_compression == "zlib_ushort":
            try:
                data = zlib.decompress(data)
            except zlib.error as exc:
                raise SensFormatError(f"frame {self.index}: depth is not valid zlib data ({exc})") from None
        return _raw_array(data, "<u2", (h.depth_height, h.depth_width), self.index, "depth").astype(np.uint16)


def _raw_array(data: bytes, dtype, shape: tuple[int, ...], index: int, what: str) -> np.ndarray:
    expected = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if len(data) != expected:
        raise SensFormatError(f"frame {index}: {what} holds {len(data)} bytes, expected {expected} for {shape}")
    return np.frombuffer(data, dtype).reshape(shape)


def _read_exact(handle, n: int, path: Path, what: str) -> bytes:
    data = handle.read(n)
    if len(data) != n:
        raise SensFormatError(f"{path}: truncated in {what}: expected {n} bytes, got {len(data)}")
    return data


def _matrix(data: bytes) -> np.ndarray:
    return np.frombuffer(data, "<f4").reshape(4, 4).astype(np.float64)


def _read_header(handle, path: Path) -> SensHeader:
    (version,) = struct.unpack("<I", _read_exact(handle, 4, path, "the header"))
    if version != SENS_VERSION:
        raise SensFormatError(f"{path}: .sens version {version}, only version {SENS_VERSION} is supported")
    (name_len,) = struct.unpack("<Q", _read_exact(handle, 8, path, "the header"))
    if name_len > 4096:
        raise SensFormatError(f"{path}: implausible sensor-name length {name_len}; not a .sens file?")
    name = _read_exact(handle, name_len, path, "the header").decode("utf-8", "replace")
    mats = [_matrix(_read_exact(handle, 64, path, "the header")) for _ in range(4)]
    c_comp, d_comp, cw, ch, dw, dh, shift, n = _HEAD.unpack(_read_exact(handle, _HEAD.size, path, "the header"))
    if c_comp not in COLOR_COMPRESSION:
        raise SensFormatError(f"{path}: unsupported colour compression type {c_comp}")
    if d_comp not in DEPTH_COMPRESSION:
        raise SensFormatError(f"{path}: unsupported depth compression type {d_comp} (only raw_ushort and zlib_ushort)")
    return SensHeader(
        intrinsic_color=mats[0],
        extrinsic_color=mats[1],
        intrinsic_depth=mats[2],
        extrinsic_depth=mats[3],
        color_width=cw,
        color_height=ch,
        depth_width=dw,
        depth_height=dh,
        sensor_name=name,
        color_compression=COLOR_COMPRESSION[c_comp],
        depth_compression=DEPTH_COMPRESSION[d_comp],
        depth_shift=float(shift),
        num_frames=int(n),
        version=version,
    )


def read_sens_header(path: str | os.PathLike) -> SensHeader:
    """The header of a .sens file (calibration, sizes, frame count)."""
    path = Path(path)
    with open(path, "rb") as handle:
        return _read_header(handle, path)


@dataclass(frozen=True)
class SensFrameEntry:
    """Where one frame sits in a .sens file, and its pose, read without decoding the frame."""

    index: int
    offset: int  # byte offset of the colour blob
    camera_to_world: np.ndarray
    timestamp_color: int
    timestamp_depth: int
    color_size: int
    depth_size: int


@dataclass
class SensIndex:
    """The header and frame table of a .sens file. `error` says where a truncated file ends (the
    frames listed before it are complete)."""

    path: Path
    header: SensHeader
    frames: list[SensFrameEntry]
    error: str | None = None


def index_sens(path: str | os.PathLike) -> SensIndex:
    """List the frames of a .sens file by reading each frame's head and seeking past its blobs (fast,
    no decoding). A file that ends early keeps the complete frames and names the first incomplete one
    in `error`; a broken header raises SensFormatError."""
    path = Path(path)
    size = path.stat().st_size
    frames: list[SensFrameEntry] = []
    with open(path, "rb") as handle:
        header = _read_header(handle, path)
        for index in range(header.num_frames):
            where = f"frame {index} of {header.num_frames}"
            try:
                values = _FRAME_HEAD.unpack(_read_exact(handle, _FRAME_HEAD.size, path, where))
            except SensFormatError as exc:
                return SensIndex(path, header, frames, str(exc))
            offset = handle.tell()
            c_size, d_size = values[18], values[19]
            if offset + c_size + d_size > size:
                error = f"{path}: truncated in {where}: its colour and depth need {c_size + d_size} bytes, {size - offset} left"
                return SensIndex(path, header, frames, error)
            pose = np.array(values[:16], np.float64).reshape(4, 4)
            frames.append(SensFrameEntry(index, offset, pose, values[16], values[17], c_size, d_size))
            handle.seek(offset + c_size + d_size)
    return SensIndex(path, header, frames)


def read_sens_frame(index: SensIndex, entry: SensFrameEntry) -> SensFrame:
    """Read one listed frame's blobs (random access, so frames can be loaded in any order)."""
    with open(index.path, "rb") as handle:
        handle.seek(entry.offset)
        where = f"frame {entry.index} of {index.header.num_frames}"
        color = _read_exact(handle, entry.color_size, index.path, f"{where} (colour)")
        depth = _read_exact(handle, entry.depth_size, index.path, f"{where} (depth)")
    return SensFrame(entry.index, entry.camera_to_world, entry.timestamp_color, entry.timestamp_depth, color, depth, index.header)


def iter_sens_frames(path: str | os.PathLike) -> Iterator[SensFrame]:
    """The frames of a .sens file in order; after the complete ones, a file that ends early raises
    SensFormatError naming the file and the frame."""
    index = index_sens(path)
    for entry in index.frames:
        yield read_sens_frame(index, entry)
    if index.error is not None:
        raise SensFormatError(index.error)


def encode_color(image: np.ndarray, compression: str = "jpeg", quality: int = 95) -> bytes:
    """Colour bytes for a .sens frame from an RGB image."""
    if compression == "raw":
        return np.ascontiguousarray(image, np.uint8).tobytes()
    ext = {"jpeg": ".jpg", "png": ".png"}[compression]
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if compression == "jpeg" else []
    ok, buf = cv2.imencode(ext, cv2.cvtColor(np.ascontiguousarray(image, np.uint8), cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"cannot encode a colour image of shape {image.shape}")
    return buf.tobytes()


def encode_depth(depth_raw: np.ndarray, compression: str = "zlib_ushort") -> bytes:
    """Depth bytes for a .sens frame from a uint16 depth map in raw units."""
    data = np.ascontiguousarray(depth_raw, "<u2").tobytes()
    return zlib.compress(data) if compression == "zlib_ushort" else data


def write_sens(
    path: str | os.PathLike,
    header: SensHeader,
    frames: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
    timestamps_us: Iterable[int] | None = None,
) -> int:
    """Write a .sens file from (camera_to_world 4x4, RGB image, uint16 raw depth) triples; returns the
    number of frames. Images must match the header's sizes; the frame count is filled in at the end."""
    path = Path(path)
    color_code = {v: k for k, v in COLOR_COMPRESSION.items()}[header.color_compression]
    depth_code = {v: k for k, v in DEPTH_COMPRESSION.items()}[header.depth_compression]
    name = header.sensor_name.encode()
    stamps = iter(timestamps_us) if timestamps_us is not None else None
    count = 0
    with open(path, "wb") as out:
        out.write(struct.pack("<IQ", SENS_VERSION, len(name)) + name)
        for matrix in (header.intrinsic_color, header.extrinsic_color, header.intrinsic_depth, header.extrinsic_depth):
            out.write(np.asarray(matrix, "<f4").reshape(16).tobytes())
        count_at = out.tell() + _HEAD.size - 8
        out.write(
            _HEAD.pack(color_code, depth_code, header.color_width, header.color_height, header.depth_width,
                       header.depth_height, header.depth_shift, 0)
        )
        for pose, image, depth in frames:
            if image.shape[:2] != (header.color_height, header.color_width):
                raise ValueError(f"frame {count}: colour is {image.shape[:2]}, header says {(header.color_height, header.color_width)}")
            if depth.shape != (header.depth_height, header.depth_width):
                raise ValueError(f"frame {count}: depth is {depth.shape}, header says {(header.depth_height, header.depth_width)}")
            stamp = next(stamps) if stamps is not None else count * 33_333
            color_bytes, depth_bytes = encode_color(image, header.color_compression), encode_depth(depth, header.depth_compression)
            out.write(np.asarray(pose, "<f4").reshape(16).tobytes())
            out.write(struct.pack("<QQQQ", stamp, stamp, len(color_bytes), len(depth_bytes)))
            out.write(color_bytes + depth_bytes)
            count += 1
        out.seek(count_at)
        out.write(struct.pack("<Q", count))
    return count
