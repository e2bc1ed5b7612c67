"""Fetch the open datasets from their official hosts into the raw layout `prepare` reads
(`i2pbench download`); the per-dataset declarations are in `sources.py`."""

from .errors import BadArchive, DownloadError, HostUnreachable
from .fetch import FetchConfig
from .runner import ArchiveResult, archive_url, download_dataset, select_archives
from .sources import SOURCES
from .spec import Archive, LicensedDataset, OpenDataset

__all__ = [
    "Archive", "ArchiveResult", "BadArchive", "DownloadError", "FetchConfig", "HostUnreachable", "LicensedDataset", "OpenDataset",
    "SOURCES", "archive_url", "download_dataset", "select_archives",
]
