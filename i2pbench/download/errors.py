"""The errors of `i2pbench download`: one line each, naming the file or the URL."""

from __future__ import annotations

from ..errors import I2PBenchError


class DownloadError(I2PBenchError, RuntimeError):
    """A download, check or extraction failed; the message names the file or URL and what to do."""


class BadArchive(DownloadError):
    """An archive is unusable: wrong size or SHA-256, corrupt, or not laid out as declared."""


class HostUnreachable(DownloadError):
    """The host of a URL could not be reached (offline, DNS, refused connection, time-out)."""

    def __init__(self, message: str, host: str):
        super().__init__(message)
        self.host = host
