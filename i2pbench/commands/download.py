"""`i2pbench download DATASET --to RAW`: fetch an open dataset into the raw layout `prepare` reads,
or print the steps for a dataset behind a licence agreement."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..download.config import FetchConfig

DEFAULTS = FetchConfig()


def main(
    dataset: str = typer.Argument(..., help="7scenes, tum or rgbdv2 (downloaded); scannet or kitti (licence: prints the steps)."),
    to: Optional[Path] = typer.Option(None, "--to", help="Raw root to fill, the --raw of prepare; archives are kept in TO/downloads/."),
    scenes: Optional[str] = typer.Option(None, help="Comma-separated scenes: 7-Scenes scenes (chess,...) or TUM sequences (freiburg1_desk,...); default: all."),
    list_: bool = typer.Option(False, "--list", help="Show the scenes/sequences, their archives and sizes where known (recorded ones with --to)."),
    base_url: Optional[str] = typer.Option(None, envvar="I2PBENCH_DOWNLOAD_BASE", help="Fetch every archive as `BASE_URL/<archive name>` instead of from its official host (a mirror)."),
    remove_archives: bool = typer.Option(False, help="Delete each archive once extracted (its checksum stays recorded)."),
    attempts: int = typer.Option(DEFAULTS.attempts, help="Transfers tried per archive; each resumes where the last broke off."),
    timeout: float = typer.Option(DEFAULTS.timeout, help="Seconds a connection may stay silent."),
    quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Fetch a dataset's archives into the raw layout prepare reads.

    Fetches from the official hosts (resuming partial files), checks size and SHA-256 (recorded on the
    first download) and extracts atomically into TO, so that `i2pbench prepare DATASET --raw TO` runs
    next. Extracted archives are skipped. Offline, put the named files into TO/downloads/ and re-run:
    only the extraction runs."""
    from ..errors import ConfigError
    from ..download.runner import download_dataset
    from ..download.sources import download_sources
    from ..download.spec import LicensedDataset
    from ..download.report import describe_licensed, list_table, results_table

    sources = download_sources()
    source = sources.get(dataset)
    if source is None:
        raise ConfigError(f"unknown dataset {dataset!r}; known: {', '.join(sources)}")
    if isinstance(source, LicensedDataset):
        typer.echo(describe_licensed(source))
        return
    if list_:
        typer.echo(list_table(source, to, base_url))
        return
    if to is None:
        raise ConfigError("--to RAW is required: the folder to download and extract into")
    if to.exists() and not to.is_dir():
        raise ConfigError(f"--to {to}: not a folder")
    wanted = [s.strip() for s in scenes.split(",") if s.strip()] if scenes else None
    config = FetchConfig(timeout=timeout, attempts=attempts, progress=not quiet)
    results = download_dataset(source, to, wanted, base_url, config, remove_archives)
    typer.echo(results_table(results))
    failed = [r for r in results if r.status == "failed"]
    for result in failed:
        typer.secho(f"error: {result.error}", fg="red", err=True)
    if failed:
        raise typer.Exit(1)
    typer.echo(f"raw data ready in {to}; next: i2pbench prepare {source.name} --raw {to} --out DATA")
