"""`download_dataset`: for each selected archive of an open dataset, skip it when its folder is
already extracted, else take the archive from the downloads folder or fetch it, check it, extract it."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from urllib.parse import urlsplit

from ..config import ConfigError
from .errors import BadArchive, DownloadError, HostUnreachable
from .extract import clear_staging, extract
from .fetch import FetchConfig, fetch, unreachable
from .integrity import ChecksumRecord, check
from .spec import Archive, OpenDataset

DOWNLOADS = "downloads"  # under the raw root: archives, partial files, checksums.json
STAGING = ".extracting"  # under the downloads folder


@dataclass(frozen=True)
class ArchiveResult:
    """What happened to one archive. status: `extracted`, `present` (its folder was already there:
    skipped) or `failed` (`error` says why); obtained: `downloaded`, `resumed`, `local file` (already
    in the downloads folder) or `` when nothing was needed."""

    archive: Archive
    status: Literal["extracted", "present", "failed"]
    obtained: Literal["downloaded", "resumed", "local file", ""] = ""
    error: str = ""


def select_archives(dataset: OpenDataset, scenes: Sequence[str] | None) -> list[Archive]:
    """The archives holding `scenes` (all when None or empty); ConfigError for an unknown scene, listing
    the known ones, or when the dataset's archives are not per scene."""
    if not scenes:
        return list(dataset.archives)
    if dataset.whole:
        raise ConfigError(f"{dataset.name}: --scenes does not apply. {dataset.whole}")
    known = {a.scene: a for a in dataset.archives}
    unknown = [s for s in scenes if s not in known]
    if unknown:
        raise ConfigError(f"{dataset.name}: unknown scene {', '.join(map(repr, unknown))}; known: {', '.join(known)}")
    return [known[s] for s in dict.fromkeys(scenes)]


def archive_url(archive: Archive, base_url: str | None) -> str:
    """The official URL, or BASE/<file name> when a base URL (a mirror, a test server) is given."""
    return f"{base_url.rstrip('/')}/{archive.filename}" if base_url else archive.url


def download_dataset(dataset: OpenDataset, raw_root: Path, scenes: Sequence[str] | None = None, base_url: str | None = None,
                     config: FetchConfig = FetchConfig(), remove_archives: bool = False) -> list[ArchiveResult]:
    """Fetch, check and extract the archives of `scenes` into `raw_root` (the `--raw` of `prepare`),
    one result per archive; a failed archive does not stop the others. Archives stay in
    `raw_root/downloads/` unless `remove_archives`; a host found unreachable is not tried again."""
    archives = select_archives(dataset, scenes)
    downloads = Path(raw_root) / DOWNLOADS
    clear_staging(downloads / STAGING)
    record = ChecksumRecord(downloads)
    unreachable_hosts: set[str] = set()
    results = []
    try:
        for archive in archives:
            try:
                results.append(_one(archive, Path(raw_root), downloads, archive_url(archive, base_url), record, config,
                                    remove_archives, unreachable_hosts))
            except DownloadError as exc:
                results.append(ArchiveResult(archive, "failed", error=str(exc)))
    finally:
        clear_staging(downloads / STAGING)
    return results


def _one(archive: Archive, raw_root: Path, downloads: Path, url: str, record: ChecksumRecord, config: FetchConfig,
         remove_archives: bool, unreachable_hosts: set[str]) -> ArchiveResult:
    if (raw_root / archive.dest).exists():
        return ArchiveResult(archive, "present")
    target = downloads / archive.filename
    fetched = not target.exists()
    if fetched:
        host = urlsplit(url).hostname or url
        if host in unreachable_hosts:
            raise unreachable(url, target, "not tried: it could not be reached for an earlier archive")
        try:
            result = fetch(url, target, config)
        except HostUnreachable as exc:
            unreachable_hosts.add(exc.host)
            raise
        obtained, path = ("resumed" if result.resumed else "downloaded"), result.part
    else:
        obtained, path = "local file", target
    recorded = record.get(url)
    try:
        value = check(path, archive, url, recorded)
        if fetched:
            os.replace(path, target)
        extract(target, archive, raw_root, downloads / STAGING)
    except BadArchive as exc:  # a file this run fetched is deleted, one placed by hand is kept
        if not fetched:
            raise BadArchive(f"{exc}; delete {target} to download it again") from None
        for leftover in (path, target):
            leftover.unlink(missing_ok=True)
        raise BadArchive(f"{exc}; the download was deleted: re-run to fetch it again") from None
    if recorded is None:
        record.put(url, archive.filename, value)
    if remove_archives:
        target.unlink()
    return ArchiveResult(archive, "extracted", obtained)
