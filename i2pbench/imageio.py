"""PNG encoding and decoding of images, depth maps and label maps (OpenCV underneath)."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np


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
