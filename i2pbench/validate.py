"""Checks a data root against the I2P sample format (both versions): schema, lengths, GT poses (finite,
rigid, scorable, not near the identity), clouds, intrinsics, recomputed overlap, cloud references, and the
manifest (readable, its hashes, every file listed)."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from .convert.overlap import sample_overlap
from .errors import DataError
from .evaluate import check_ground_truth
from .format import SCHEMAS, SPLITS
from .geometry import is_near_identity, is_rigid
from .reader import CloudIndex, FormatError, PartReader, find_parts
from .sample import Sample
from .store import MANIFEST, read_manifest, scene_files, sha256_file

OVERLAP_TOLERANCE = 0.01
NEAR_IDENTITY = (1.0, 0.01)  # degrees, metres: a GT this close to the identity registers a method that answers it


@dataclass
class ValidationReport:
    """Errors (each naming a file or sample), warnings, and counts of what was checked."""

    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    parts: int = 0
    samples: int = 0
    per_dataset: Counter = field(default_factory=Counter)

    @property
    def ok(self) -> bool:
        return not self.errors


def intrinsics_problem(K: np.ndarray, width: int, height: int) -> str | None:
    """Why K is not a sane pinhole matrix for a width x height image, or None."""
    if not np.isfinite(K).all():
        return "intrinsics are not finite"
    if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
        return f"intrinsics last row / lower triangle are not [0 0 1] / 0: {K.tolist()}"
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        return f"focal lengths must be positive: fx={K[0, 0]}, fy={K[1, 1]}"
    if not (-0.5 <= K[0, 2] <= width - 0.5 and -0.5 <= K[1, 2] <= height - 0.5):
        return f"principal point ({K[0, 2]}, {K[1, 2]}) outside the {width}x{height} image"
    return None


def sample_problems(sample: Sample) -> list[str]:
    """Everything wrong with one decoded sample."""
    problems = []
    if sample.split not in SPLITS:
        problems.append(f"split {sample.split!r} is not one of {SPLITS}")
    try:
        check_ground_truth(sample)  # what scoring refuses, in scoring's words
    except DataError as exc:
        problems.append(f"data error: {exc}")
    else:
        if not is_rigid(sample.T_cam_from_cloud):
            problems.append("T_cam_from_cloud is not a rigid transform within 1e-4")
    if is_rigid(sample.T_cam_from_cloud, tol=1e-3) and is_near_identity(sample.T_cam_from_cloud, *NEAR_IDENTITY):
        problems.append(f"the GT pose is within {NEAR_IDENTITY[0]} degree and {NEAR_IDENTITY[1] * 100:.0f} cm of the identity: "
                        "a method answering the identity would register it (prepare it again: clouds are stored in a world or random frame)")
    if len(sample.points) == 0:
        problems.append("the cloud is empty")
    elif not np.isfinite(sample.points).all():
        problems.append("the cloud has non-finite points")
    k_problem = intrinsics_problem(sample.intrinsics, sample.width, sample.height)
    if k_problem:
        problems.append(k_problem)
    if sample.depth is not None and not sample.depth_scale > 0:
        problems.append(f"depth_scale must be positive, is {sample.depth_scale}")
    if not problems and len(sample.points):
        recomputed = sample_overlap(sample)
        if not abs(recomputed - sample.overlap) <= OVERLAP_TOLERANCE:
            problems.append(f"stored overlap {sample.overlap:.4f} differs from recomputed {recomputed:.4f}")
    problems.extend(graph_problems(sample))
    return problems


def graph_problems(sample: Sample) -> list[str]:
    """Inconsistencies between seg2d, seg3d and edges."""
    if sample.edges is None:
        return []
    if sample.seg2d is None or sample.seg3d is None:
        return ["edges are present without seg2d and seg3d"]
    problems = []
    ids2d, ids3d = set(np.unique(sample.seg2d).tolist()) - {0}, set(np.unique(sample.seg3d).tolist()) - {-1}
    unknown = [(int(e["i"]), int(e["j"])) for e in sample.edges if e["i"] not in ids2d or e["j"] not in ids3d]
    if unknown:
        problems.append(f"{len(unknown)} edges name segments that do not exist, e.g. {unknown[0]}")
    iou = sample.edges["iou"]
    if len(iou) and not ((iou > 0) & (iou <= 1)).all():
        problems.append("edge IoUs must lie in (0, 1]")
    return problems


def check_schema(path: Path, schema: pa.Schema, version: int) -> list[str]:
    """Columns whose type differs from the sample schema of their format version."""
    out = []
    for f in SCHEMAS[version]:
        if f.name in schema.names and not schema.field(f.name).type.equals(f.type):
            out.append(f"{path}: column {f.name} is {schema.field(f.name).type}, expected {f.type}")
    return out


def validate_part(path: Path, report: ValidationReport, seen_ids: set[str], clouds: CloudIndex | None, used: set[str]) -> None:
    """Check one part file row by row, adding what is wrong to the report; records the clouds it uses."""
    try:
        reader = PartReader(path, clouds)
    except (FormatError, OSError, pa.ArrowException) as exc:
        report.errors.append(str(exc))
        return
    if reader.version >= 2 and clouds is None:
        report.errors.append(f"{path}: format_version 2 part without readable cloud tables")
        return
    report.errors.extend(check_schema(path, reader.handle.schema_arrow, reader.version))
    report.parts += 1
    for group in range(reader.num_row_groups):
        try:
            table = reader.read_groups([group])
        except FormatError as exc:
            report.errors.append(str(exc))
            continue
        if "cloud_id" in table.schema.names:
            used.update(c for c in table["cloud_id"].to_pylist() if c is not None)
        for k in range(table.num_rows):
            row = table.slice(k, 1)
            sid = row["sample_id"][0].as_py()
            report.samples += 1
            try:
                sample = reader.decode(row)[0]
            except FormatError as exc:
                report.errors.append(str(exc))
                continue
            report.per_dataset[sample.dataset] += 1
            if sid in seen_ids:
                report.errors.append(f"{path}: sample {sid}: duplicate sample_id")
            seen_ids.add(sid)
            report.errors.extend(f"{path}: sample {sid}: {p}" for p in sample_problems(sample))


def validate_manifest(dataset_dir: Path, parts: list[Path], report: ValidationReport) -> None:
    """Compare a dataset's parts with its manifest (absent manifest: a warning)."""
    try:
        manifest = read_manifest(dataset_dir)
    except FormatError as exc:
        report.errors.append(str(exc))
        return
    if manifest is None:
        report.warnings.append(f"{dataset_dir}: no {MANIFEST} (written by another tool?); hashes not checked")
        return
    if manifest.get("mixed_parameters"):
        report.warnings.append(f"{dataset_dir}: scene(s) {manifest['mixed_parameters']} were prepared with other parameters than the dataset's (see their entries in {MANIFEST})")
    listed = {}
    for scene, entry in manifest.get("scenes", {}).items():
        listed.update(entry.get("files", {}))
    for rel, digest in listed.items():
        path = dataset_dir / rel
        if not path.exists():
            report.errors.append(f"{path}: listed in {MANIFEST} but missing")
        elif sha256_file(path) != digest:
            report.errors.append(f"{path}: SHA-256 differs from {MANIFEST}")
    for path in sorted({f for part in parts for f in scene_files(part.parent)}):
        if str(path.relative_to(dataset_dir)) not in listed:
            report.errors.append(f"{path}: not listed in {dataset_dir / MANIFEST}")


def validate_data(root: str | os.PathLike) -> ValidationReport:
    """Validate every part under a data root (or one part file)."""
    root = Path(root)
    report = ValidationReport()
    if not root.exists():
        report.errors.append(f"{root}: no such data root")
        return report
    parts = find_parts(root)
    if not parts:
        report.errors.append(f"{root}: no part-*.parquet files found")
        return report
    seen: set[str] = set()
    for scene_dir in sorted({p.parent for p in parts}):
        try:
            clouds = CloudIndex(scene_dir)
        except FormatError as exc:
            report.errors.append(str(exc))
            clouds = None
        used: set[str] = set()
        for part in (p for p in parts if p.parent == scene_dir):
            validate_part(part, report, seen, clouds, used)
        unused = sorted(set(clouds.where) - used) if clouds is not None else []
        if unused:
            report.warnings.append(f"{scene_dir}: {len(unused)} clouds no sample refers to, e.g. {unused[0]}")
    if root.is_dir():
        for dataset_dir in sorted({p.parent.parent for p in parts}):
            validate_manifest(dataset_dir, [p for p in parts if p.parent.parent == dataset_dir], report)
    return report
