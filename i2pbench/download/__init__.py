"""Fetch the open datasets from their official hosts into the raw layout `prepare` reads
(`i2pbench download`); each dataset declares its sources in its own package (`datasets/<name>/download.py`,
the converter's `download` attribute)."""

from .errors import BadArchive, DownloadError, HostUnreachable
from .fetch import FetchConfig
from .runner import ArchiveResult, archive_url, download_dataset, select_archives
from .sources import download_sources
from .spec import Archive, LicensedDataset, OpenDataset

__all__ = [
    "Archive", "ArchiveResult", "BadArchive", "DownloadError", "FetchConfig", "HostUnreachable", "LicensedDataset", "OpenDataset",
    "download_sources", "archive_url", "download_dataset", "select_archives",
]
