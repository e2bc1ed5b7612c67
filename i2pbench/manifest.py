"""A dataset's `manifest.json` and the files it vouches for: reading it with its checks, SHA-256 of files
(computed once per process per path, size and modification time), and verifying a part or cloud table
against the hash the manifest recorded when it was written.

The reader verifies every table the first time a process opens it, so a file changed after it was
written (bit rot, an edit, a copy under another name) is refused with its name instead of being read.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from .errors import FormatError
from .format import READABLE_VERSIONS

MANIFEST = "manifest.json"


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _stat_key(path: Path) -> tuple[str, int, int, int]:
    """What identifies a version of a file: its path, size, modification time and inode (files are
    replaced by renames, which give them a new inode)."""
    stat = path.stat()
    return str(path.resolve()), stat.st_size, stat.st_mtime_ns, stat.st_ino


@functools.lru_cache(maxsize=None)
def _cached_sha256(path: str, size: int, mtime_ns: int, inode: int) -> str:
    return sha256_file(path)


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file, hashed once per process for each (path, size, modification time, inode)."""
    return _cached_sha256(*_stat_key(Path(path)))


def parse_manifest(path: Path, text: str) -> dict[str, Any]:
    """A manifest's content, checked: a JSON object of a readable format_version with a `scenes` object;
    FormatError naming the file otherwise."""
    try:
        manifest = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("scenes", {}), dict):
        raise FormatError(f"{path}: not an i2pbench manifest (a JSON object with a 'scenes' object)")
    version = manifest.get("format_version", 1)
    if version not in READABLE_VERSIONS:
        raise FormatError(f"{path}: format_version {version!r}; this i2pbench reads {' and '.join(map(str, READABLE_VERSIONS))}")
    return manifest


@functools.lru_cache(maxsize=64)
def _cached_files(path: str, size: int, mtime_ns: int, inode: int) -> dict[str, str]:
    return listed_files(parse_manifest(Path(path), Path(path).read_text()))


def read_manifest(dataset_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The dataset's manifest, or None when it has none; FormatError naming the file when it is not
    valid JSON or not of a readable format_version."""
    path = Path(dataset_dir) / MANIFEST
    if not path.is_file():
        return None
    return parse_manifest(path, path.read_text())


def listed_files(manifest: dict[str, Any]) -> dict[str, str]:
    """Path relative to the dataset folder -> SHA-256, for every file of every scene of a manifest."""
    listed: dict[str, str] = {}
    for entry in manifest.get("scenes", {}).values():
        listed.update(entry.get("files") or {})
    return listed


def verified_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a sample or cloud table (`DATA/<dataset>/<scene>/<file>`), checked against its
    dataset's manifest when there is one: FormatError naming the file when the manifest does not list it
    or recorded another hash. Hashed once per process per path, size and modification time."""
    path = Path(path)
    digest = file_sha256(path)
    dataset_dir = path.parent.parent
    manifest_path = dataset_dir / MANIFEST
    if not manifest_path.is_file():
        return digest
    listed = _cached_files(*_stat_key(manifest_path))
    rel = path.relative_to(dataset_dir).as_posix()
    if rel not in listed:
        raise FormatError(f"{path}: not listed in {manifest_path} (a file this dataset's writer did not write; `i2pbench validate` lists such files)")
    if listed[rel] != digest:
        raise FormatError(f"{path}: SHA-256 differs from the one {manifest_path} recorded when it was written: the file has changed (bit rot or an edit); prepare the scene again")
    return digest
