"""Size and SHA-256 checks of archives, against their declaration and against the record kept next to
the downloads (`checksums.json`: URL -> file name, size, SHA-256 of the first good download)."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import BadArchive, DownloadError
from .spec import Archive

RECORD_FILE = "checksums.json"


@dataclass(frozen=True)
class Fingerprint:
    """The byte count and SHA-256 (hex) of a file."""

    size: int
    sha256: str


def fingerprint(path: Path, chunk_size: int = 1 << 20) -> Fingerprint:
    """Size and SHA-256 of `path`, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(chunk_size):
            digest.update(chunk)
    return Fingerprint(path.stat().st_size, digest.hexdigest())


class ChecksumRecord:
    """The JSON record of the archives downloaded into one folder, keyed by URL."""

    def __init__(self, folder: Path):
        self.path = folder / RECORD_FILE
        try:
            raw = json.loads(self.path.read_text()) if self.path.exists() else {}
            self._entries = {url: Fingerprint(int(e["size"]), str(e["sha256"])) for url, e in raw.items()}
            self._names = {url: str(e["file"]) for url, e in raw.items()}
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise DownloadError(f"{self.path}: not a checksum record ({exc}); delete it to record anew") from None

    def get(self, url: str) -> Fingerprint | None:
        """The recorded fingerprint of the file fetched from `url`, None when none is recorded."""
        return self._entries.get(url)

    def put(self, url: str, filename: str, value: Fingerprint) -> None:
        """Record `value` for `url` and rewrite the file atomically."""
        self._entries[url] = value
        self._names[url] = filename
        data = {u: {"file": self._names[u], **asdict(f)} for u, f in sorted(self._entries.items())}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        os.replace(tmp, self.path)


def check(path: Path, archive: Archive, url: str, recorded: Fingerprint | None) -> Fingerprint:
    """The fingerprint of `path`; BadArchive naming the file and the URL when its size or SHA-256
    differs from the declared value (`archive.size`, `archive.sha256`) or from the recorded one."""
    expectations = [("declared in i2pbench.download.sources", archive.size, archive.sha256)]
    if recorded is not None:
        expectations.append((f"recorded in {path.parent / RECORD_FILE} on the first download (delete that entry if the host "
                             "changed the file)", recorded.size, recorded.sha256))
    size = path.stat().st_size
    for origin, want_size, _ in expectations:
        if want_size is not None and size != want_size:
            raise BadArchive(f"{path} (from {url}): {size} bytes, {want_size} {origin}")
    got = fingerprint(path)
    for origin, _, want_sha in expectations:
        if want_sha is not None and got.sha256 != want_sha.lower():
            raise BadArchive(f"{path} (from {url}): SHA-256 {got.sha256}, {want_sha} {origin}")
    return got
