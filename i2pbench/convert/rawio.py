"""Reading raw dataset files with the checks converters need: truncated images, odd number formats,
quaternion poses. Every failure raises FrameError naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import imageio
from ..geometry import make_pose
from .records import FrameError

JPEG_END = b"\xff\xd9"


def read_bytes(path: str | Path, missing: str = "missing_file") -> bytes:
    """A file's bytes. FrameError: `missing` (the reason) when it does not exist, `unreadable_file` when
    it is a directory, a symbolic-link loop or otherwise cannot be read."""
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise FrameError(missing, path, "file does not exist") from None
    except IsADirectoryError:
        raise FrameError("unreadable_file", path, "is a directory, not a file") from None
    except OSError as exc:
        raise FrameError("unreadable_file", path, exc.strerror or str(exc)) from None


def read_text(path: str | Path, missing: str = "missing_file") -> str:
    """A text file's content (UTF-8); FrameError as `read_bytes`, and `unreadable_file` when not text."""
    try:
        return read_bytes(path, missing).decode()
    except UnicodeDecodeError as exc:
        raise FrameError("unreadable_file", path, f"not a text file ({exc})") from None


def read_colour(path: str | Path) -> np.ndarray:
    """RGB uint8 from a PNG or JPEG file. OpenCV fills a truncated JPEG with grey instead of failing, so
    a JPEG must end with its end-of-image marker."""
    data = read_bytes(path)
    if not data:
        raise FrameError("unreadable_image", path, "file is empty (0 bytes)")
    if str(path).lower().endswith((".jpg", ".jpeg")) and not data.rstrip(b"\x00").endswith(JPEG_END):
        raise FrameError("unreadable_image", path, "JPEG is truncated (no end-of-image marker)")
    try:
        return imageio.decode_rgb(data)
    except imageio.ImageDecodeError as exc:
        raise FrameError("unreadable_image", path, str(exc)) from None


def read_depth(path: str | Path) -> np.ndarray:
    """The raw uint16 values of a single-channel depth PNG."""
    data = read_bytes(path)
    if not data:
        raise FrameError("unreadable_image", path, "file is empty (0 bytes)")
    try:
        return imageio.decode_gray16(data)
    except imageio.ImageDecodeError as exc:
        raise FrameError("unreadable_image", path, str(exc)) from None


def parse_numbers(text: str, path: str | Path) -> np.ndarray:
    """All whitespace-separated numbers of a text (tabs, CRLF and `e+000` exponents are fine)."""
    try:
        return np.array([float(tok) for tok in text.split()], np.float64)
    except ValueError as exc:
        raise FrameError("bad_pose", path, f"not a list of numbers ({exc})") from None


def read_matrix(path: str | Path, shape: tuple[int, int] = (4, 4)) -> np.ndarray:
    """A matrix stored as whitespace-separated numbers (e.g. a 7-Scenes or ScanNet pose file)."""
    values = parse_numbers(read_text(path, missing="missing_pose"), path)
    if values.size != shape[0] * shape[1]:
        raise FrameError("bad_pose", path, f"{values.size} numbers, expected {shape[0]}x{shape[1]}")
    return values.reshape(shape)


def pose_from_quaternion(t: np.ndarray, q: np.ndarray, scalar_first: bool) -> np.ndarray:
    """4x4 from a translation and a quaternion (w, x, y, z when `scalar_first`, else x, y, z, w).
    Non-finite or zero quaternions give a non-finite pose, which the pipeline skips as `nonfinite_pose`."""
    q = np.asarray(q, np.float64)
    xyzw = np.roll(q, -1) if scalar_first else q
    norm = np.linalg.norm(xyzw)
    if not np.isfinite(xyzw).all() or not np.isfinite(t).all() or norm < 1e-9:
        return np.full((4, 4), np.nan)
    return make_pose(Rotation.from_quat(xyzw / norm).as_matrix(), t)
