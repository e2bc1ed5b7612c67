"""`i2pbench prepare DATASET --raw ROOT --out DATA`: convert a raw dataset into I2P samples."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Optional

import typer

from ..convert.config import PrepareConfig

DEFAULTS = PrepareConfig()


def main(
    dataset: str = typer.Argument(..., help="Converter name: 7scenes, tum, rgbdv2, ... (see the error for the full list)."),
    raw: Path = typer.Option(..., "--raw", help="Root of the raw dataset in its native layout."),
    out: Path = typer.Option(..., "--out", help="Data root; samples go to OUT/<dataset>/<scene>/part-*.parquet."),
    scenes: Optional[str] = typer.Option(None, help="Comma-separated scenes to convert (default: every scene found)."),
    pairing: str = typer.Option(DEFAULTS.pairing, help="fragment (2D3D-MATR fused fragments) or single (own depth, GT = identity)."),
    fragment_frames: int = typer.Option(DEFAULTS.fragment_frames, help="Depth frames fused into one fragment cloud."),
    stride: int = typer.Option(DEFAULTS.stride, help="Every STRIDE-th frame of a sequence becomes an image sample."),
    voxel: float = typer.Option(DEFAULTS.voxel, help="Voxel size of the cloud in metres."),
    max_points: int = typer.Option(DEFAULTS.max_points, help="Cap on cloud points (seeded subsample)."),
    min_overlap: float = typer.Option(DEFAULTS.min_overlap, help="Minimum fraction of cloud points visible in a paired image."),
    max_depth: float = typer.Option(DEFAULTS.max_depth, help="Depth beyond this (m) is not fused into clouds."),
    seed: int = typer.Option(DEFAULTS.seed, help="Seed of the point cap subsample."),
    workers: int = typer.Option(DEFAULTS.workers, help="Worker processes."),
    strict: bool = typer.Option(False, help="Stop at the first bad frame; its scene is not written."),
    overwrite: bool = typer.Option(False, help="Redo scenes already prepared (and allow changed parameters)."),
    segmenter: Optional[str] = typer.Option(None, help="Fill seg2d/seg3d/edges with this segmenter (i2pbench.segment)."),
    image_encoding: str = typer.Option(DEFAULTS.image_encoding, help="Stored image: png, source (the raw file's bytes where exact), raw, raw-lz4, raw-zstd."),
    depth_encoding: str = typer.Option(DEFAULTS.depth_encoding, help="Stored depth and seg2d maps: same choices."),
    cloud: Optional[str] = typer.Option(None, help="rgbdv2: fuse (default) or scene-ply (crop pc/XX.ply to the frusta)."),
    fuse_scans: Optional[int] = typer.Option(None, help="kitti: LiDAR scans fused on each side of the image's frame (default 5)."),
    fov_margin: Optional[float] = typer.Option(None, help="kitti: pixels the kept view extends past the stored image (default 40)."),
    camera: Optional[str] = typer.Option(None, help="kitti: left (image_2, P2; default) or right (image_3, P3)."),
    max_depth_scale: Optional[float] = typer.Option(None, help="kitti: scale the cloud so its farthest point is this far (off by default)."),
    depth_scale: Optional[float] = typer.Option(None, help="rgbd-folder: depth PNG units per metre (default 1000)."),
    split_dir: Optional[Path] = typer.Option(None, help="scannet: folder with scannetv2_{train,val,test}.txt (default: every scene is test)."),
    option: list[str] = typer.Option([], "--option", "-O", help="Dataset option KEY=VALUE (repeatable), e.g. -O undistort=false for tum."),
    quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Convert a raw RGB-D dataset into I2P samples: images at 640x480 with registered depth, clouds
    fused from fragments (or single frames), voxel-downsampled with colour, GT pose, split and overlap.
    Bad frames are skipped, logged and counted in the manifest; finished scenes are reused on a rerun."""
    from tabulate import tabulate

    from ..convert import ConfigError, ConversionError, get_converter
    from ..convert.config import parse_options
    from ..convert.pipeline import prepare

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    try:
        config = PrepareConfig.from_dict(
            dict(pairing=pairing, fragment_frames=fragment_frames, stride=stride, voxel=voxel, max_points=max_points,
                 min_overlap=min_overlap, max_depth=max_depth, seed=seed, workers=workers, strict=strict, segmenter=segmenter,
                 image_encoding=image_encoding, depth_encoding=depth_encoding)
        )
        named = dict(cloud=cloud, fuse_scans=fuse_scans, fov_margin=fov_margin, camera=camera,
                     max_depth_scale=max_depth_scale, depth_scale=depth_scale)
        options = parse_options(dataset, option + [f"{k}={v}" for k, v in named.items() if v is not None])
        if split_dir is not None:
            options["split_dir"] = str(split_dir)
        converter = get_converter(dataset)(raw, options)
        wanted = [s.strip() for s in scenes.split(",") if s.strip()] if scenes else None
        summary = prepare(converter, out, config, wanted, overwrite=overwrite, progress=not quiet)
    except ConfigError as exc:
        typer.secho(f"error: {exc}", fg="red", err=True)
        raise typer.Exit(2) from None
    except ConversionError as exc:
        typer.secho(f"error: {exc}", fg="red", err=True)
        raise typer.Exit(1) from None
    reasons = sorted(summary.skipped_total())
    rows = []
    for scene in summary.written:
        written, skipped = summary.written[scene], summary.skipped[scene]
        rows.append([scene, written["train"], written["val"], written["test"], *(skipped[r] for r in reasons)])
    if rows:
        typer.echo(tabulate(rows, headers=["scene", "train", "val", "test", *(f"skip:{r}" for r in reasons)]))
    if summary.reused:
        typer.echo(f"already prepared (use --overwrite to redo): {', '.join(summary.reused)}")
    total = summary.skipped_total()
    typer.echo(f"{summary.n_samples} samples written to {summary.dataset_dir}; frames skipped: {sum(total.values())}" + (f" {dict(total)}" if total else ""))
