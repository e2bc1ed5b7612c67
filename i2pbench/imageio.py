"""Encoding and decoding of images, depth maps and label maps: PNG/JPEG through OpenCV, and the media
encodings of the sample format (`i2pbench.format.MEDIA_ENCODINGS`)."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from .format import ENCODED_MEDIA


class ImageDecodeError(ValueError):
    """An encoded image could not be decoded."""


def encode_png(array: np.ndarray, compression: int = 1) -> bytes:
    """PNG bytes of an HxW (uint8/uint16) or HxWx3 RGB uint8 array."""
    if array.ndim == 3:
        array = cv2.cvtColor(np.ascontiguousarray(array), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise ValueError(f"cannot PNG-encode an array of shape {array.shape} and dtype {array.dtype}")
    return buf.tobytes()


def decode_rgb(data: bytes) -> np.ndarray:
    """HxWx3 uint8 RGB from encoded bytes (PNG or JPEG)."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ImageDecodeError("not a decodable colour image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def decode_gray16(data: bytes) -> np.ndarray:
    """HxW uint16 from an encoded single-channel PNG (8-bit input is widened)."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2:
        raise ImageDecodeError("not a decodable single-channel image")
    return image.astype(np.uint16, copy=False)


def encode_media(array: np.ndarray, encoding: str, source: bytes | None = None) -> bytes:
    """Bytes of an image (HxWx3 uint8) or 16-bit map (HxW uint16) in a media encoding: `source` gives
    the raw file's bytes when passed (the caller vouches that they decode to `array`) and PNG otherwise,
    `png` PNG, and the raw encodings the C-order pixels (uint16 little-endian; Parquet compresses them)."""
    if encoding == "source" and source is not None:
        return source
    if encoding in ENCODED_MEDIA:
        return encode_png(array)
    return np.ascontiguousarray(array, array.dtype.newbyteorder("<")).tobytes()


def decode_media(data, encoding: str, shape: tuple[int, ...], dtype) -> np.ndarray:
    """The array stored by `encode_media` (`data`: bytes or a buffer); `shape` and `dtype` are what the
    sample's columns say it is, which raw pixels must match in size. Raises ImageDecodeError."""
    if encoding in ENCODED_MEDIA:
        return decode_rgb(data) if len(shape) == 3 else decode_gray16(data)
    dtype = np.dtype(dtype).newbyteorder("<")
    expected = int(np.prod(shape)) * dtype.itemsize
    if len(data) != expected:
        raise ImageDecodeError(f"raw pixels are {len(data)} bytes, {'x'.join(map(str, shape))} {dtype.name} needs {expected}")
    return np.frombuffer(data, dtype).reshape(shape).astype(dtype.newbyteorder("="))


def _read_file(path, decode: Callable[[bytes], np.ndarray]) -> np.ndarray:
    """`decode` applied to the file's bytes; an ImageDecodeError is re-raised naming the file."""
    try:
        with open(path, "rb") as handle:
            return decode(handle.read())
    except ImageDecodeError as exc:
        raise ImageDecodeError(f"{path}: {exc}") from None


def read_rgb(path) -> np.ndarray:
    """Read a colour image file as RGB uint8; raises ImageDecodeError naming the file."""
    return _read_file(path, decode_rgb)


def read_gray16(path) -> np.ndarray:
    """Read a 16-bit (or 8-bit) single-channel PNG; raises ImageDecodeError naming the file."""
    return _read_file(path, decode_gray16)
