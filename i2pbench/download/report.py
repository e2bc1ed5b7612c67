"""Text for `i2pbench download`: the `--list` table, the per-archive results and the steps for the
datasets behind a licence agreement."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from tabulate import tabulate
from tqdm import tqdm

from .integrity import ChecksumRecord
from .runner import DOWNLOADS, ArchiveResult, archive_url
from .spec import LicensedDataset, OpenDataset

STATUS = {"extracted": "extracted", "present": "already extracted (skipped)", "failed": "FAILED"}


def size_text(size: int) -> str:
    """A byte count for people: `1.4GiB`."""
    return tqdm.format_sizeof(size, suffix="B", divisor=1024)


def list_table(dataset: OpenDataset, raw_root: Path | None = None, base_url: str | None = None) -> str:
    """The dataset's scenes with archive, size (declared, else recorded under `raw_root`, else unknown)
    and URL; with `raw_root`, also whether each is extracted or downloaded there."""
    record = ChecksumRecord(raw_root / DOWNLOADS) if raw_root is not None else None
    rows = []
    for archive in dataset.archives:
        url = archive_url(archive, base_url)
        recorded = record.get(url) if record is not None else None
        size = size_text(archive.size) if archive.size else f"{size_text(recorded.size)} (recorded)" if recorded else "unknown"
        row = [archive.scene, archive.filename, size, url]
        if raw_root is not None:
            row.append("extracted" if (raw_root / archive.dest).exists()
                       else "downloaded" if (raw_root / DOWNLOADS / archive.filename).exists() else "")
        rows.append(row)
    headers = ["scene", "archive", "size", "url"] + (["in " + str(raw_root)] if raw_root is not None else [])
    lines = [f"{dataset.title} ({dataset.name}): {len(dataset.archives)} archives; {dataset.page}; licence: {dataset.licence}"]
    if dataset.whole:
        lines.append(dataset.whole)
    return "\n".join([*lines, tabulate(rows, headers=headers)])


def results_table(results: Sequence[ArchiveResult]) -> str:
    """One row per archive: scene, archive, what happened, how it was obtained."""
    rows = [[r.archive.scene, r.archive.filename, STATUS[r.status], r.obtained] for r in results]
    return tabulate(rows, headers=["scene", "archive", "status", "obtained"])


def describe_licensed(dataset: LicensedDataset) -> str:
    """The official steps to get a licensed dataset, the folder layout `prepare` reads and its command."""
    steps = [f"  {k}. {step}" for k, step in enumerate(dataset.steps, 1)]
    layout = [f"  {line}" for line in dataset.layout]
    return "\n".join([
        f"{dataset.title} ({dataset.name}) needs a licence agreement ({dataset.licence}), so i2pbench does not download it.",
        f"Official page: {dataset.page}",
        "Steps:", *steps,
        "Folder layout that prepare reads:", *layout,
        "Then:", f"  {dataset.prepare}",
    ])
