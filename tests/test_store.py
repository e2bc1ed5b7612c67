"""Write/read round trips, atomic writes, resume, and clear errors on bad parts."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from i2pbench.format import FORMAT_VERSION, METADATA_KEY, SAMPLE_SCHEMA
from i2pbench.reader import FormatError, SampleReader, read_samples
from i2pbench.sample import edges_array
from i2pbench.store import DatasetWriter, read_manifest
from i2pbench.toy import toy_sample


def _segmented(sample):
    rng = np.random.default_rng(1)
    sample.seg2d = rng.integers(0, 7, sample.image.shape[:2]).astype(np.uint16)
    sample.seg3d = rng.integers(-1, 5, len(sample.points)).astype(np.int32)
    sample.edges = edges_array([1, 2, 6], [0, 4, 3], [0.75, 0.125, 1.0])
    return sample


def write(root, samples, scene="room", **kw):
    writer = DatasetWriter(root, "toy", "toy-converter", "1.0", {"voxel": 0.015}, **kw)
    with writer.scene(scene) as sw:
        for s in samples:
            sw.add(s)
    return writer


def test_round_trip_is_bit_exact(tmp_path):
    samples = [toy_sample(0, frame=0), _segmented(toy_sample(1, frame=1, split="train")), toy_sample(2, frame=2, depth_scale=5000.0)]
    samples[2].depth = None
    write(tmp_path, samples)
    back = read_samples(tmp_path)
    assert [b.sample_id for b in back] == [s.sample_id for s in samples]
    for a, b in zip(samples, back):
        for name in ("image", "points", "colors", "intrinsics", "T_cam_from_cloud"):
            va, vb = getattr(a, name), getattr(b, name)
            assert va.dtype == vb.dtype or name in ("intrinsics",), name
            assert np.array_equal(va, vb), name
        for name in ("depth", "seg2d", "seg3d", "edges"):
            va, vb = getattr(a, name), getattr(b, name)
            assert (va is None) == (vb is None), name
            if va is not None:
                assert np.array_equal(va, vb), name
        assert (a.dataset, a.scene, a.sequence, a.frame, a.split) == (b.dataset, b.scene, b.sequence, b.frame, b.split)
        assert np.float32(a.overlap) == b.overlap and np.float32(a.depth_scale) == b.depth_scale
        assert a.source == b.source


def test_schema_metadata_and_layout(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    schema = pq.read_schema(part)
    assert schema.remove_metadata().equals(SAMPLE_SCHEMA)
    meta = json.loads(schema.metadata[METADATA_KEY])
    assert meta["format_version"] == FORMAT_VERSION and meta["converter"] == "toy-converter"
    assert "pixels" in meta["conventions"] and meta["parameters"] == {"voxel": 0.015}
    column = pq.ParquetFile(part).metadata.row_group(0)
    codecs = {column.column(k).path_in_schema.split(".")[0]: column.column(k).compression for k in range(column.num_columns)}
    assert codecs["image"] == "UNCOMPRESSED" and codecs["points"] == "ZSTD"
    manifest = read_manifest(tmp_path / "toy")
    assert manifest["scenes"]["room"]["samples"] == {"test": 1}


def test_row_groups_hold_at_most_64_samples(tmp_path, monkeypatch):
    sample = toy_sample(0)
    sample.points, sample.colors = sample.points[:10], sample.colors[:10]
    many = []
    for k in range(70):
        s = toy_sample(0, frame=k)
        s.points, s.colors = sample.points, sample.colors
        s.image = s.image[:8, :8].copy()
        s.depth = s.depth[:8, :8].copy()
        s.intrinsics = s.intrinsics.copy()
        s.intrinsics[0, 2] = s.intrinsics[1, 2] = 3.5
        many.append(s)
    write(tmp_path, many)
    meta = pq.ParquetFile(tmp_path / "toy" / "room" / "part-00000.parquet").metadata
    assert [meta.row_group(g).num_rows for g in range(meta.num_row_groups)] == [64, 6]
    assert len(SampleReader(tmp_path)) == 70


def test_interrupted_scene_leaves_no_part_and_rerun_completes(tmp_path):
    writer = DatasetWriter(tmp_path, "toy", "toy", "1", {})
    with pytest.raises(KeyboardInterrupt):
        with writer.scene("room") as sw:
            sw.add(toy_sample(0))
            raise KeyboardInterrupt
    scene_dir = tmp_path / "toy" / "room"
    assert list(scene_dir.iterdir()) == []
    assert not writer.is_done("room")
    write(tmp_path, [toy_sample(0)])
    assert len(read_samples(tmp_path)) == 1


def test_resume_skips_finished_scene_unless_parameters_change(tmp_path):
    write(tmp_path, [toy_sample(0)])
    assert DatasetWriter(tmp_path, "toy", "toy-converter", "1.0", {"voxel": 0.015}).is_done("room")
    assert not DatasetWriter(tmp_path, "toy", "toy-converter", "1.0", {"voxel": 0.02}).is_done("room")
    assert not DatasetWriter(tmp_path, "toy", "toy-converter", "1.0", {"voxel": 0.015}, overwrite=True).is_done("room")
    (tmp_path / "toy" / "room" / "part-00000.parquet").unlink()
    assert not DatasetWriter(tmp_path, "toy", "toy-converter", "1.0", {"voxel": 0.015}).is_done("room")


def test_rewriting_a_scene_replaces_its_parts(tmp_path):
    write(tmp_path, [toy_sample(0, frame=k) for k in range(3)])
    write(tmp_path, [toy_sample(0, frame=9)], overwrite=True)
    assert [s.frame for s in read_samples(tmp_path)] == [9]


def test_truncated_part_gives_error_naming_file(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    with pytest.raises(FormatError, match="part-00000.parquet"):
        list(SampleReader(tmp_path))


def test_corrupt_image_gives_error_naming_sample(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    table = pq.read_table(part)
    broken = table.set_column(table.schema.get_field_index("image"), "image", [[b"not a png"]])
    pq.write_table(broken, part)
    with pytest.raises(FormatError, match=r"part-00000.parquet: sample toy/room/seq-01/0"):
        list(SampleReader(tmp_path))


def test_wrong_format_version_is_refused(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    table = pq.read_table(part)
    meta = json.loads(table.schema.metadata[METADATA_KEY])
    meta["format_version"] = 99
    pq.write_table(table.replace_schema_metadata({METADATA_KEY: json.dumps(meta)}), part)
    with pytest.raises(FormatError, match="format_version 99"):
        SampleReader(tmp_path)


def test_length_mismatch_names_sample(tmp_path):
    sample = toy_sample(0)
    sample.colors = sample.colors[:-1]
    with pytest.raises(ValueError, match="toy/room/seq-01/0"):
        write(tmp_path, [sample])


def test_filters_and_torch_dataset(tmp_path):
    from i2pbench.torch_dataset import I2PDataset

    write(tmp_path, [toy_sample(0, frame=0, split="train"), toy_sample(1, frame=1, split="test")])
    write(tmp_path, [toy_sample(2, frame=0, scene="hall")], scene="hall")
    assert [s.sample_id for s in SampleReader(tmp_path, splits="train")] == ["toy/room/seq-01/0"]
    assert len(SampleReader(tmp_path, scenes="hall")) == 1
    dataset = I2PDataset(SampleReader(tmp_path, splits="test"), transform=lambda s: s.frame)
    assert len(dataset) == 2 and sorted(dataset[k] for k in range(2)) == [0, 1]
