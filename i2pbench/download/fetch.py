"""Fetch one URL into a `.part` file: a progress bar, resume of an earlier partial transfer with an
HTTP range request (`Range: bytes=N-`), a clean restart when the server ignores the range (200), and
automatic retries of a transfer that breaks off, each resuming where the last stopped."""

from __future__ import annotations

import http.client
import re
from dataclasses import dataclass
from pathlib import Path
from urllib.error import HTTPError, URLError
from urllib.parse import urlsplit
from urllib.request import Request, urlopen

from tqdm import tqdm

from .. import __version__
from .config import FetchConfig
from .errors import DownloadError, HostUnreachable

USER_AGENT = f"i2pbench/{__version__} (dataset download)"
CONTENT_RANGE = re.compile(r"bytes (\d+)-(\d+)/(\d+|\*)$")
UNSATISFIED_RANGE = re.compile(r"bytes \*/(\d+)$")


@dataclass(frozen=True)
class FetchResult:
    """part: the complete `.part` file; resumed: the last request continued a partial file (left by an
    earlier run or a broken attempt) instead of starting from byte 0."""

    part: Path
    resumed: bool


class _Interrupted(Exception):
    """A transfer broke off (or must restart); the `.part` file keeps what arrived."""


def part_path(target: Path) -> Path:
    """The partial file a download of `target` writes to."""
    return target.with_name(target.name + ".part")


def unreachable(url: str, target: Path, reason: object) -> HostUnreachable:
    """The error for a host that cannot be reached, telling how to download the file by hand."""
    host = urlsplit(url).hostname or url
    return HostUnreachable(
        f"cannot reach {host} ({reason}) for {url}: if this machine is offline, download that file by hand to "
        f"{target} and re-run; the download is then skipped and only the extraction runs",
        host,
    )


def fetch(url: str, target: Path, config: FetchConfig) -> FetchResult:
    """Download `url` into `part_path(target)`, resuming a partial file left there, retrying a broken
    transfer up to `config.attempts` times; the caller checks the complete part and renames it."""
    part = part_path(target)
    part.parent.mkdir(parents=True, exist_ok=True)
    last: _Interrupted | None = None
    for _ in range(config.attempts):
        try:
            return FetchResult(part, _transfer(url, part, target, config))
        except _Interrupted as exc:
            last = exc
    have = part.stat().st_size if part.exists() else 0
    raise DownloadError(f"{url}: transfer broke off {config.attempts} times ({last}); {part} keeps {have} bytes: re-run to resume")


def _open(url: str, offset: int, target: Path, timeout: float):
    headers = {"User-Agent": USER_AGENT}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        return urlopen(Request(url, headers=headers), timeout=timeout)
    except HTTPError as exc:
        if exc.code == 416 and offset:
            return exc  # the range starts at or past the end: maybe the part is already whole
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from None
    except URLError as exc:
        raise unreachable(url, target, exc.reason) from None
    except (OSError, http.client.HTTPException) as exc:  # connected, then the server hung up or went silent
        raise _Interrupted(f"no answer: {exc!r}") from None


def _read(response, size: int, received: int) -> bytes:
    try:
        return response.read(size)
    except (OSError, http.client.HTTPException) as exc:
        raise _Interrupted(f"connection lost after {received} bytes: {exc!r}") from None


def _transfer(url: str, part: Path, target: Path, config: FetchConfig) -> bool:
    """One request: append to the part (206), rewrite it (200), or accept it as whole (416 at its size);
    True when it kept the bytes already in the part."""
    offset = part.stat().st_size if part.exists() else 0
    response = _open(url, offset, target, config.timeout)
    with response:
        if response.status == 416:
            match = UNSATISFIED_RANGE.match(response.headers.get("Content-Range", ""))
            if match and int(match.group(1)) == offset:
                return True
            part.unlink()
            raise _Interrupted(f"the server refused the range of a {offset}-byte partial file; restarting")
        if response.status == 206:
            match = CONTENT_RANGE.match(response.headers.get("Content-Range", ""))
            if not match or int(match.group(1)) != offset:
                raise DownloadError(f"{url}: asked for bytes {offset}-, got Content-Range {response.headers.get('Content-Range')!r}")
            total = None if match.group(3) == "*" else int(match.group(3))
            mode = "ab"
        else:  # 200: the whole file, whether or not a range was asked for
            length = response.headers.get("Content-Length")
            total, offset, mode = (int(length) if length else None), 0, "wb"
        received = offset
        with open(part, mode) as out, tqdm(total=total, initial=offset, unit="B", unit_scale=True, unit_divisor=1024,
                                             desc=target.name, disable=not config.progress) as bar:
            while chunk := _read(response, config.chunk_size, received):
                try:
                    out.write(chunk)
                except OSError as exc:
                    raise DownloadError(f"{part}: cannot write ({exc})") from None
                received += len(chunk)
                bar.update(len(chunk))
    if total is not None and received < total:
        raise _Interrupted(f"connection closed after {received} of {total} bytes")
    if total is not None and received > total:
        raise DownloadError(f"{url}: received {received} bytes, the server announced {total}")
    return mode == "ab"
