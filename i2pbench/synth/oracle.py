"""The object-id oracle written next to synthetic raw data, and file writers shared by the layouts.

For every native image file `RAWDIR/<rel>.<ext>` (colour and depth alike) the generator writes
`RAWDIR/oracle/<rel>.objects.png`: a uint16 PNG in that image's own pixel grid holding the id of the
object seen at each pixel (0 = nothing hit: sky or beyond the scene). For every native point file
(`velodyne/*.bin`, `pc/*.ply`) it writes `RAWDIR/oracle/<rel>.objects.npy`: one uint16 id per point,
in file order. Ids are per scene and are listed with names and kinds in `RAWDIR/synth.json`.
The `oracle/` folder matches no native name pattern, so converters scanning RAWDIR ignore it.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..errors import NotFoundError
from ..imageio import encode_png, read_gray16

ORACLE_DIR = "oracle"
MANIFEST = "synth.json"
POINT_SUFFIXES = (".bin", ".ply")


def oracle_path(rawdir: Path, native_rel: str | Path) -> Path:
    """Where the oracle of the native file `native_rel` (relative to `rawdir`) lives."""
    rel = Path(native_rel)
    suffix = ".objects.npy" if rel.suffix in POINT_SUFFIXES else ".objects.png"
    return Path(rawdir) / ORACLE_DIR / rel.with_suffix(suffix)


def find_rawdir(native_file: str | Path) -> Path:
    """The synthetic RAWDIR holding `native_file` (the nearest parent with a synth.json)."""
    path = Path(native_file).resolve()
    for parent in path.parents:
        if (parent / MANIFEST).is_file():
            return parent
    raise NotFoundError(f"{native_file}: not inside a synthetic raw folder (no {MANIFEST} in any parent)")


def read_oracle(native_file: str | Path) -> np.ndarray:
    """Object ids of a native synthetic file: HxW uint16 for an image, (N,) uint16 for a point file."""
    rawdir = find_rawdir(native_file)
    path = oracle_path(rawdir, Path(native_file).resolve().relative_to(rawdir))
    if not path.is_file():
        raise NotFoundError(f"{native_file}: no oracle file {path}")
    return np.load(path) if path.suffix == ".npy" else read_gray16(path)


def read_manifest(rawdir: str | Path) -> dict:
    """The parsed synth.json of a synthetic raw folder."""
    return json.loads((Path(rawdir) / MANIFEST).read_text())


def write_image_ids(rawdir: Path, native_rel: str | Path, ids: np.ndarray) -> None:
    """Write the per-pixel oracle of a native image."""
    write_bytes(oracle_path(rawdir, native_rel), encode_png(ids.astype(np.uint16)))


def write_point_ids(rawdir: Path, native_rel: str | Path, ids: np.ndarray) -> None:
    """Write the per-point oracle of a native point file."""
    path = oracle_path(rawdir, native_rel)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, ids.astype(np.uint16))


def write_bytes(path: Path, data: bytes) -> None:
    """Write a file, creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    """Write a text file byte for byte (no newline translation), creating its folder."""
    write_bytes(path, text.encode())


def write_png(path: Path, array: np.ndarray) -> None:
    """Write an RGB uint8 or single-channel uint16 array as PNG."""
    write_bytes(path, encode_png(array))


def write_jpeg(path: Path, rgb: np.ndarray, quality: int = 92) -> None:
    """Write an RGB uint8 image as JPEG."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"{path}: cannot JPEG-encode an image of shape {rgb.shape}")
    write_bytes(path, buf.tobytes())
