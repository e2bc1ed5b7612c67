"""Writing format_version 1 datasets as the i2pbench releases before format_version 2 did (same schema,
row groups of 64, Parquet options), so that tests and benchmarks can read and migrate them (the package
itself only writes format_version 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from i2pbench import imageio
from i2pbench.arrow_codec import fixed_list, nested_list
from i2pbench.format import CONVENTIONS, METADATA_KEY, SAMPLE_SCHEMA_V1, leaf_paths
from i2pbench.sample import EDGE_DTYPE
from i2pbench.store import parameters_key, sha256_file

V1_ROW_GROUP = 64


def v1_row(s) -> dict:
    png = lambda a, dtype: None if a is None else imageio.encode_png(np.asarray(a).astype(dtype))  # noqa: E731
    return {
        "sample_id": s.sample_id, "dataset": s.dataset, "scene": s.scene, "sequence": s.sequence, "frame": int(s.frame),
        "split": s.split, "image": png(s.image, np.uint8), "image_width": s.width, "image_height": s.height,
        "depth": png(s.depth, np.uint16), "depth_scale": float(s.depth_scale), "intrinsics": np.asarray(s.intrinsics, np.float64).reshape(9),
        "points": np.asarray(s.points, np.float32), "colors": np.asarray(s.colors, np.uint8),
        "T_cam_from_cloud": np.asarray(s.T_cam_from_cloud, np.float64).reshape(16), "overlap": float(s.overlap),
        "seg2d": png(s.seg2d, np.uint16), "seg3d": None if s.seg3d is None else np.asarray(s.seg3d, np.int32),
        "edges": None if s.edges is None else np.asarray(s.edges, EDGE_DTYPE), "source": json.dumps(s.source, sort_keys=True),
    }  # fmt: skip


def write_v1_scene(root: Path, dataset: str, scene: str, samples: list, parameters: dict | None = None, parts: int = 1) -> list[Path]:
    """A format_version 1 scene (`parts` part files) and its manifest entry, as the v1 DatasetWriter wrote them."""
    parameters = parameters or {}
    meta = {"format_version": 1, "conventions": CONVENTIONS, "converter": "v1-fixture", "converter_version": "1", "i2pbench_version": "0.1.0", "parameters": parameters}
    schema = SAMPLE_SCHEMA_V1.with_metadata({METADATA_KEY: json.dumps(meta, sort_keys=True).encode()})
    scene_dir = Path(root) / dataset / scene
    scene_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, chunk in enumerate(np.array_split(np.arange(len(samples)), parts)):
        rows = [v1_row(samples[i]) for i in chunk]
        columns = []
        for f in SAMPLE_SCHEMA_V1:
            values = [r[f.name] for r in rows]
            if pa.types.is_fixed_size_list(f.type):
                columns.append(fixed_list(values, f.type))
            elif pa.types.is_list(f.type):
                columns.append(nested_list(values, f.type))
            else:
                columns.append(pa.array(values, f.type))
        path = scene_dir / f"part-{k:05d}.parquet"
        codecs = {c: ("NONE" if c.split(".")[0] in ("image", "depth", "seg2d") else "ZSTD") for c in leaf_paths(SAMPLE_SCHEMA_V1)}
        pq.write_table(pa.Table.from_arrays(columns, schema=schema), path, row_group_size=V1_ROW_GROUP, compression=codecs,
                       use_dictionary=["dataset", "scene", "sequence", "split"], use_byte_stream_split=["points.list.element.list.element"])
        paths.append(path)
    manifest_path = Path(root) / dataset / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"format_version": 1, "dataset": dataset, "scenes": {}}
    manifest["parameters"] = parameters
    splits: dict[str, int] = {}
    for s in samples:
        splits[s.split] = splits.get(s.split, 0) + 1
    manifest["scenes"][scene] = {
        "parameters_key": parameters_key(parameters), "samples": splits, "n_samples": len(samples), "skipped": {}, "skipped_frames": [],
        "files": {str(p.relative_to(Path(root) / dataset)): sha256_file(p) for p in paths},
    }  # fmt: skip
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True))
    return paths
