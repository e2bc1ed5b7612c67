"""`i2pbench migrate DATA`."""

from __future__ import annotations

from pathlib import Path

import typer

from ..media import MediaEncoding

DEFAULTS = MediaEncoding()


def main(
    data: Path = typer.Argument(..., help="Data root (`DATA/<dataset>/<scene>/part-*.parquet`)."),
    image_encoding: str = typer.Option(DEFAULTS.image, help="png, source, raw, raw-lz4 or raw-zstd (see docs/format.md)."),
    depth_encoding: str = typer.Option(DEFAULTS.depth, help="Encoding of depth and seg2d maps (same choices)."),
) -> None:
    """Rewrite format_version 1 data in format_version 2, in place.

    Each fragment's cloud is stored once, media in the chosen encodings; samples read back identical.
    Rerun to finish an interrupted migration."""
    from ..config import ConfigError
    from ..migrate import migrate_data
    from ..reader import FormatError

    try:
        report = migrate_data(data, MediaEncoding(image_encoding, depth_encoding), progress=typer.echo)
    except ConfigError as exc:
        typer.secho(f"error: {exc}", fg="red", err=True)
        raise typer.Exit(2) from None
    except (FileNotFoundError, FormatError) as exc:
        typer.secho(str(exc), fg="red", err=True)
        raise typer.Exit(1) from None
    before, after = sum(report.bytes_before.values()), sum(report.bytes_after.values())
    typer.echo(f"migrated {len(report.samples)} scenes ({sum(report.samples.values())} samples, {before / 1e6:.1f} MB -> {after / 1e6:.1f} MB); "
               f"{len(report.unchanged)} already in format_version 2")
