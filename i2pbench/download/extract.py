"""Atomic extraction: unpack an archive into a staging folder on the same file system, find the folder
its declaration names, unpack nested archives inside it, then rename it into place. A failure leaves
nothing half-extracted and touches nothing outside the staging folder."""

from __future__ import annotations

import gzip
import os
import shutil
import tarfile
import tempfile
import zipfile
import zlib
from pathlib import Path, PurePosixPath

from .errors import BadArchive, DownloadError
from .spec import Archive

FORMATS = {".zip": "zip", ".tgz": "tar", ".tar.gz": "tar", ".tar": "tar"}
CORRUPT = (zipfile.BadZipFile, tarfile.TarError, EOFError, zlib.error, gzip.BadGzipFile)


def split_suffix(name: str) -> tuple[str, str]:
    """(stem, format) of an archive file name: `seq-01.zip` -> (`seq-01`, `zip`); DownloadError otherwise."""
    for suffix, kind in FORMATS.items():
        if name.endswith(suffix):
            return name[: -len(suffix)], kind
    raise DownloadError(f"{name}: not an archive i2pbench can unpack (expected one of {', '.join(FORMATS)})")


def _check_member(name: str, label: str) -> None:
    path = PurePosixPath(name)
    if path.is_absolute() or ".." in path.parts:
        raise BadArchive(f"{label}: member {name!r} would land outside the extraction folder; not extracted")


def unpack(path: Path, into: Path, label: str | None = None) -> None:
    """Unpack the zip or tar archive `path` into the folder `into` (created). `label` names the archive
    in errors (default: its path); a corrupt archive raises BadArchive saying so, a failure to write
    DownloadError."""
    label = label or str(path)
    _, kind = split_suffix(path.name)
    try:
        into.mkdir(parents=True, exist_ok=True)
        if kind == "zip":
            with zipfile.ZipFile(path) as archive:
                for name in archive.namelist():
                    _check_member(name, label)
                archive.extractall(into)
        else:
            safe = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
            with tarfile.open(path) as archive:
                for member in archive:  # one pass: a .tgz is decompressed once
                    _check_member(member.name, label)
                    if not (member.isfile() or member.isdir()):
                        raise BadArchive(f"{label}: member {member.name!r} is a link or device; not extracted")
                    archive.extract(member, into, **safe)
    except CORRUPT as exc:
        raise BadArchive(f"{label}: corrupt archive, cannot extract it ({exc})") from None
    except OSError as exc:
        raise DownloadError(f"{label}: cannot extract into {into} ({exc})") from None


def find_content(root: Path, pattern: str, label: str) -> Path:
    """The shallowest folder under `root` (itself included) holding an entry that matches `pattern`."""
    level = [root]
    while level:
        hits = [folder for folder in level if any(folder.glob(pattern))]
        if len(hits) > 1:
            names = ", ".join(str(h.relative_to(root)) for h in hits)
            raise BadArchive(f"{label}: {len(hits)} folders hold {pattern!r} ({names}); expected one")
        if hits:
            return hits[0]
        level = sorted(child for folder in level for child in folder.iterdir() if child.is_dir())
    raise BadArchive(f"{label}: no folder in the archive holds {pattern!r}; is it the right archive?")


def _unpack_nested(inner: Path, label: str) -> None:
    """Replace the archive `inner` by a folder named after it with its content (the archive's single
    top-level folder of that name, or everything in it)."""
    stem, _ = split_suffix(inner.name)
    target = inner.with_name(stem)
    if target.exists():
        raise BadArchive(f"{label}: holds both {inner.name} and {stem}/; not extracted")
    scratch = inner.with_name(f".{stem}.unpacking")
    unpack(inner, scratch, label)
    entries = list(scratch.iterdir())
    single = len(entries) == 1 and entries[0].is_dir() and entries[0].name == stem
    try:
        os.rename(entries[0] if single else scratch, target)
        shutil.rmtree(scratch, ignore_errors=True)
        inner.unlink()
    except OSError as exc:
        raise DownloadError(f"{label}: cannot unpack it in place ({exc})") from None


def extract(path: Path, archive: Archive, raw_root: Path, staging: Path) -> Path:
    """Unpack the downloaded `path` of `archive` to `raw_root / archive.dest` through a folder under
    `staging` (which must be on the same file system); returns the destination."""
    dest = raw_root / archive.dest
    staging.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f"{dest.name}-", dir=staging))
    try:
        unpack(path, stage)
        content = find_content(stage, archive.content, str(path))
        if archive.nested:
            for inner in sorted(content.glob(archive.nested)):
                _unpack_nested(inner, f"{path} > {inner.relative_to(stage)}")
        try:
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.rename(content, dest)
        except OSError as exc:
            raise DownloadError(f"{path}: cannot move the extracted folder to {dest} ({exc})") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return dest


def clear_staging(staging: Path) -> None:
    """Remove the staging folder and whatever an interrupted run left in it."""
    shutil.rmtree(staging, ignore_errors=True)
