"""Write/read round trips of both format versions, media encodings, clouds stored once, migration,
random access, the torch dataset, atomic writes, resume, and clear errors on bad parts."""

from __future__ import annotations

import json
import pickle

import cv2
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from v1_store import write_v1_scene

from i2pbench import imageio
from i2pbench.geometry import overlap_ratio
from i2pbench.format import CLOUD_SCHEMA, FORMAT_VERSION, MEDIA_ENCODINGS, METADATA_KEY, SAMPLE_SCHEMA, MediaEncoding
from i2pbench.migrate import migrate_data
from i2pbench.reader import FormatError, SampleReader, find_parts, read_samples
from i2pbench.sample import edges_array
from i2pbench.store import DatasetWriter, read_manifest
from i2pbench.toy import toy_sample
from i2pbench.validate import validate_data


def _segmented(sample):
    rng = np.random.default_rng(1)
    sample.seg2d = rng.integers(0, 7, sample.image.shape[:2]).astype(np.uint16)
    sample.seg3d = rng.integers(-1, 5, len(sample.points)).astype(np.int32)
    sample.edges = edges_array([1, 2, 6], [0, 4, 3], [0.75, 0.125, 1.0])
    return sample


def fragment(n: int = 3, split: str = "test", start: int = 0):
    """n samples sharing one cloud (the same arrays), like the images of a fragment."""
    samples = [toy_sample(k, frame=start + k, split=split) for k in range(n)]
    for s in samples[1:]:
        s.points, s.colors = samples[0].points, samples[0].colors
        s.overlap = overlap_ratio(s.points, s.T_cam_from_cloud, s.intrinsics, s.width, s.height, s.depth_m)
    return samples


def mixed(start: int = 0):
    """Samples covering the optional columns: segmented, without depth, another depth scale."""
    samples = [toy_sample(0, frame=start), _segmented(toy_sample(1, frame=start + 1, split="train")), toy_sample(2, frame=start + 2, depth_scale=5000.0)]
    samples[2].depth = None
    return samples


def sum_x(sample) -> tuple[str, float]:
    return sample.sample_id, float(sample.points[:, 0].sum())


def write(root, samples, scene="room", media=None, **kw):
    writer = DatasetWriter(root, "toy", "toy-converter", "1.0", {"voxel": 0.015}, media=media, **kw)
    with writer.scene(scene) as sw:
        for s in samples:
            sw.add(s)
    return writer


def assert_same_samples(a_list, b_list):
    assert [b.sample_id for b in b_list] == [a.sample_id for a in a_list]
    for a, b in zip(a_list, b_list):
        for name in ("image", "points", "colors", "intrinsics", "T_cam_from_cloud"):
            va, vb = getattr(a, name), getattr(b, name)
            assert va.dtype == vb.dtype or name in ("intrinsics",), name
            assert np.array_equal(va, vb), name
        for name in ("depth", "seg2d", "seg3d", "edges"):
            va, vb = getattr(a, name), getattr(b, name)
            assert (va is None) == (vb is None), name
            if va is not None:
                assert va.dtype == vb.dtype and np.array_equal(va, vb), name
        assert (a.dataset, a.scene, a.sequence, a.frame, a.split) == (b.dataset, b.scene, b.sequence, b.frame, b.split)
        assert np.float32(a.overlap) == np.float32(b.overlap) and np.float32(a.depth_scale) == np.float32(b.depth_scale)
        assert a.source == b.source


@pytest.mark.parametrize("encoding", sorted(MEDIA_ENCODINGS))
def test_each_media_encoding_round_trips_exactly(tmp_path, encoding):
    samples = mixed()
    write(tmp_path, samples, media=MediaEncoding(encoding, encoding))
    assert_same_samples(samples, read_samples(tmp_path))
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    meta = json.loads(pq.read_schema(part).metadata[METADATA_KEY])
    assert meta["media"] == {"image": encoding, "depth": encoding, "seg2d": encoding}
    group = pq.ParquetFile(part).metadata.row_group(1)
    codecs = {group.column(k).path_in_schema: group.column(k).compression for k in range(group.num_columns)}
    expected = {"NONE": "UNCOMPRESSED", "LZ4": "LZ4", "ZSTD": "ZSTD"}[MEDIA_ENCODINGS[encoding]]
    assert codecs["image"] == codecs["depth"] == codecs["seg2d"] == expected and codecs["source"] == "ZSTD"
    image = pq.read_table(part, columns=["image"])["image"][0].as_py()
    assert (image[:4] == b"\x89PNG") == (encoding in ("png", "source"))
    if encoding.startswith("raw"):  # the pixels as they are, C order
        assert image == samples[0].image.tobytes()


def test_source_encoding_keeps_the_file_bytes():
    image = toy_sample(0).image
    jpeg = cv2.imencode(".jpg", image[..., ::-1])[1].tobytes()
    assert imageio.encode_media(image, "source", jpeg) == jpeg
    assert imageio.encode_media(image, "source")[:4] == b"\x89PNG"  # no file bytes: PNG
    decoded = imageio.decode_media(jpeg, "source", image.shape, np.uint8)
    np.testing.assert_array_equal(decoded, cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1])
    with pytest.raises(imageio.ImageDecodeError, match="raw pixels are 5 bytes"):
        imageio.decode_media(b"12345", "raw-lz4", (2, 2), np.uint16)


def test_layout_schemas_and_a_shared_cloud_stored_once(tmp_path):
    samples = fragment(3) + [toy_sample(7, frame=7)]
    write(tmp_path, samples)
    scene = tmp_path / "toy" / "room"
    assert sorted(p.name for p in scene.iterdir()) == ["clouds-00000.parquet", "part-00000.parquet"]
    part, clouds = scene / "part-00000.parquet", scene / "clouds-00000.parquet"
    assert pq.read_schema(part).remove_metadata().equals(SAMPLE_SCHEMA)
    assert pq.read_schema(clouds).remove_metadata().equals(CLOUD_SCHEMA)
    meta = json.loads(pq.read_schema(part).metadata[METADATA_KEY])
    assert meta["format_version"] == FORMAT_VERSION == 2 and meta["converter"] == "toy-converter" and meta["table"] == "samples"
    assert "pixels" in meta["conventions"] and meta["parameters"] == {"voxel": 0.015}
    assert json.loads(pq.read_schema(clouds).metadata[METADATA_KEY])["table"] == "clouds"
    # One row group per sample; one per cloud: the fragment's cloud once, the other sample's once.
    assert [pq.ParquetFile(part).metadata.row_group(g).num_rows for g in range(4)] == [1, 1, 1, 1]
    cloud_ids = pq.read_table(part, columns=["cloud_id"])["cloud_id"].to_pylist()
    assert cloud_ids[0] == cloud_ids[1] == cloud_ids[2] != cloud_ids[3]
    table = pq.read_table(clouds)
    assert pq.ParquetFile(clouds).num_row_groups == 2 and table["n_points"].to_pylist() == [len(samples[0].points), len(samples[3].points)]
    assert table["points"][0].as_py() == samples[0].points.astype("<f4").tobytes() and table["seg3d"].null_count == 2
    manifest = read_manifest(tmp_path / "toy")
    entry = manifest["scenes"]["room"]
    assert sorted(entry["files"]) == ["room/clouds-00000.parquet", "room/part-00000.parquet"] and entry["n_clouds"] == 2
    assert manifest["format_version"] == entry["format_version"] == 2 and entry["samples"] == {"test": 4}
    back = read_samples(tmp_path)
    assert_same_samples(samples, back)
    assert back[0].points is back[1].points and not back[0].points.flags.writeable  # decoded once, shared
    assert back[0].image.flags.writeable and back[0].image is not back[1].image


def test_every_table_reads_with_pandas_and_the_runner_columns(tmp_path):
    samples = fragment(2)
    samples[0] = _segmented(samples[0])
    samples[0].seg3d = None
    write(tmp_path, samples)
    part, clouds = find_parts(tmp_path)[0], tmp_path / "toy" / "room" / "clouds-00000.parquet"
    assert pq.read_table(part, columns=["sample_id", "split"]).to_pydict() == {"sample_id": [s.sample_id for s in samples], "split": ["test", "test"]}
    frame, cloud_rows = pd.read_parquet(part), pd.read_parquet(clouds)
    assert list(frame["frame"]) == [0, 1] and frame["image"].map(len).tolist() == [s.image.nbytes for s in samples]
    first = cloud_rows[cloud_rows["cloud_id"] == frame["cloud_id"][0]].iloc[0]
    np.testing.assert_array_equal(np.frombuffer(first["points"], "<f4").reshape(-1, 3), samples[0].points)
    np.testing.assert_array_equal(np.frombuffer(first["colors"], np.uint8).reshape(-1, 3), samples[0].colors)
    assert first["n_points"] == len(samples[0].points) and first["seg3d"] is None


def test_duckdb_joins_samples_with_their_clouds(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    samples = fragment(3) + [_segmented(toy_sample(5, frame=5))]
    write(tmp_path, samples)
    scene = tmp_path / "toy" / "room"
    rows = duckdb.sql(
        f"SELECT s.sample_id, c.n_points, octet_length(c.points), c.points, c.seg3d IS NULL FROM '{scene}/part-*.parquet' s "
        f"JOIN '{scene}/clouds-*.parquet' c USING (cloud_id) ORDER BY s.frame"
    ).fetchall()
    assert [r[0] for r in rows] == [s.sample_id for s in samples]
    for (sid, n, size, points, no_seg3d), s in zip(rows, samples):
        assert n == len(s.points) and size == 12 * n and no_seg3d == (s.seg3d is None)
        np.testing.assert_array_equal(np.frombuffer(points, "<f4").reshape(-1, 3), s.points)
    width, overlap = duckdb.sql(f"SELECT image_width, overlap FROM '{scene}/part-*.parquet' WHERE frame = 1").fetchall()[0]
    assert width == samples[1].width and overlap == pytest.approx(samples[1].overlap)


def test_migration_round_trip_and_equals_direct_v2(tmp_path):
    samples = [*fragment(3), *mixed(start=5)[1:], *fragment(2, split="train", start=10)]
    samples[-1] = _segmented(samples[-1])  # its cloud's seg3d differs from its fragment mate's: two clouds
    v1_root, v2_root = tmp_path / "v1", tmp_path / "v2"
    write_v1_scene(v1_root, "toy", "room", samples, {"voxel": 0.015}, parts=2)
    assert_same_samples(samples, read_samples(v1_root))  # the reader reads format_version 1
    report = migrate_data(v1_root)
    assert report.samples == {"toy/room": len(samples)} and report.bytes_after["toy/room"] > 0
    migrated = read_samples(v1_root)
    assert_same_samples(samples, migrated)
    assert validate_data(v1_root).ok, validate_data(v1_root).errors[:3]
    manifest = read_manifest(v1_root / "toy")
    assert manifest["format_version"] == 2 and manifest["parameters"] == {"voxel": 0.015, "image_encoding": "raw-lz4", "depth_encoding": "raw-zstd"}
    # Written directly with the same parameters, the tables hold the same rows.
    writer = DatasetWriter(v2_root, "toy", "v1-fixture", "1", manifest["parameters"])
    with writer.scene("room") as sw:
        for s in samples:
            sw.add(s)
    assert writer.is_done("room") and writer.key == manifest["scenes"]["room"]["parameters_key"]
    direct = read_samples(v2_root)
    assert_same_samples(direct, migrated)
    clouds = {root: pq.read_table(root / "toy" / "room" / "clouds-00000.parquet").sort_by("cloud_id") for root in (v1_root, v2_root)}
    # toy_sample(0)'s cloud, alone and with seg3d, toy_sample(1)'s with seg3d and toy_sample(2)'s: 4 clouds for 7 samples
    assert clouds[v1_root].equals(clouds[v2_root]) and len(clouds[v1_root]["cloud_id"].unique()) == 4
    tables = [pq.read_table(find_parts(root)).drop_columns([]) for root in (v1_root, v2_root)]
    assert tables[0].equals(tables[1])
    again = migrate_data(v1_root)
    assert again.samples == {} and again.unchanged == ["toy/room"]


def test_both_versions_through_reader_and_torch_dataset(tmp_path):
    from torch.utils.data import DataLoader

    from i2pbench.torch_dataset import I2PDataset

    old, new = fragment(2), [toy_sample(3, frame=3, scene="hall"), toy_sample(4, frame=4, scene="hall")]
    write_v1_scene(tmp_path, "toy", "room", old)
    write(tmp_path, new, scene="hall")
    reader = SampleReader(tmp_path)
    assert_same_samples(new + old, list(reader))
    dataset = I2PDataset(reader, transform=sum_x)
    expected = [sum_x(s) for s in new + old]
    assert [dataset[k] for k in range(len(dataset))] == expected
    clone = pickle.loads(pickle.dumps(dataset))
    assert clone[3] == expected[3]
    loader = DataLoader(dataset, batch_size=None, num_workers=2, multiprocessing_context="fork")
    assert sorted(tuple(x) for x in loader) == sorted(expected)


def test_random_access_reads_one_sample_and_equals_iteration(tmp_path):
    samples = fragment(3) + fragment(3, start=3)
    write(tmp_path, samples)
    reader = SampleReader(tmp_path, splits="test")
    index = reader.index()
    assert [g for _, g, _ in index] == list(range(6))
    for k in (4, 0, 5, 2):
        assert_same_samples([samples[k]], [reader.read(*index[k])])
    assert_same_samples([samples[1]], [reader.get(samples[1].sample_id)])


def test_row_groups_hold_one_sample_and_parts_roll_over(tmp_path, monkeypatch):
    monkeypatch.setattr("i2pbench.store.PART_BYTES", 2_000_000)
    monkeypatch.setattr("i2pbench.store.BATCH_ROWS", 4)
    many = fragment(10)
    write(tmp_path, many)
    parts = find_parts(tmp_path)
    assert len(parts) > 1 and sum(pq.ParquetFile(p).metadata.num_rows for p in parts) == 10
    assert all(pq.ParquetFile(p).metadata.row_group(g).num_rows == 1 for p in parts for g in range(pq.ParquetFile(p).num_row_groups))
    assert len(SampleReader(tmp_path)) == 10 and validate_data(tmp_path).ok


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
    (tmp_path / "toy" / "room" / "clouds-00000.parquet").unlink()
    assert not DatasetWriter(tmp_path, "toy", "toy-converter", "1.0", {"voxel": 0.015}).is_done("room")


def test_rewriting_a_scene_replaces_its_parts_and_clouds(tmp_path):
    write(tmp_path, [toy_sample(0, frame=k) for k in range(3)])
    write(tmp_path, [toy_sample(1, frame=9)], overwrite=True)
    assert [s.frame for s in read_samples(tmp_path)] == [9]
    assert pq.read_table(tmp_path / "toy" / "room" / "clouds-00000.parquet")["n_points"].to_pylist() == [20000]
    assert validate_data(tmp_path).ok


def test_truncated_part_gives_error_naming_file(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    with pytest.raises(FormatError, match="part-00000.parquet"):
        list(SampleReader(tmp_path))


@pytest.mark.parametrize("encoding", ["png", "raw-lz4"])
def test_corrupt_image_gives_error_naming_sample(tmp_path, encoding):
    write(tmp_path, [toy_sample(0)], media=MediaEncoding(encoding, encoding))
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    table = pq.read_table(part)
    broken = table.set_column(table.schema.get_field_index("image"), "image", [[b"not a png"]])
    pq.write_table(broken, part)
    with pytest.raises(FormatError, match=r"part-00000.parquet: SHA-256 differs"):  # the manifest's hash catches it first
        list(SampleReader(tmp_path))
    (tmp_path / "toy" / "manifest.json").unlink()  # written by another tool: the decoder names the sample
    with pytest.raises(FormatError, match=r"part-00000.parquet: sample toy/room/seq-01/0: (not a decodable|raw pixels are 9 bytes)"):
        list(SampleReader(tmp_path))


def test_wrong_format_version_is_refused(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    table = pq.read_table(part)
    meta = json.loads(table.schema.metadata[METADATA_KEY])
    meta["format_version"] = 99
    pq.write_table(table.replace_schema_metadata({METADATA_KEY: json.dumps(meta)}), part)
    with pytest.raises(FormatError, match="format_version 99, this reader reads 1 and 2"):
        SampleReader(tmp_path)


def test_length_mismatch_names_sample(tmp_path):
    sample = toy_sample(0)
    sample.colors = sample.colors[:-1]
    with pytest.raises(ValueError, match="toy/room/seq-01/0"):
        write(tmp_path, [sample])


def test_filters(tmp_path):
    write(tmp_path, [toy_sample(0, frame=0, split="train"), toy_sample(1, frame=1, split="test")])
    write(tmp_path, [toy_sample(2, frame=0, scene="hall")], scene="hall")
    assert [s.sample_id for s in SampleReader(tmp_path, splits="train")] == ["toy/room/seq-01/0"]
    assert len(SampleReader(tmp_path, scenes="hall")) == 1
    assert [s.frame for s in SampleReader(tmp_path, sample_ids=["toy/room/seq-01/1", "toy/hall/seq-01/0"])] == [0, 1]


def test_commands_on_both_versions_and_migrate_command(tmp_path):
    from typer.testing import CliRunner

    from i2pbench.cli import app

    runner = CliRunner()
    old = fragment(2)
    write_v1_scene(tmp_path, "toy", "room", old)
    write(tmp_path, [toy_sample(3, frame=3, scene="hall")], scene="hall")
    checked = runner.invoke(app, ["validate", str(tmp_path)])
    assert checked.exit_code == 0 and "2 parts, 3 samples" in checked.output, checked.output
    table = runner.invoke(app, ["inspect", str(tmp_path)])
    assert table.exit_code == 0 and "| toy       | hall    | test    |         1 |" in table.output and "| room    | test    |         2 |" in table.output, table.output
    for sid in ("toy/room/seq-01/1", "toy/hall/seq-01/3"):
        shown = runner.invoke(app, ["show", str(tmp_path), sid, "--out", str(tmp_path / "s.png")])
        assert shown.exit_code == 0 and (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    bad = runner.invoke(app, ["migrate", str(tmp_path), "--image-encoding", "webp"])
    assert bad.exit_code == 2 and "image encoding must be one of" in bad.output
    done = runner.invoke(app, ["migrate", str(tmp_path), "--image-encoding", "png"])
    assert done.exit_code == 0 and "migrated 1 scenes (2 samples" in done.output and "1 already in format_version 2" in done.output, done.output
    assert_same_samples(old, read_samples(tmp_path, scenes="room"))
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    assert json.loads(pq.read_schema(part).metadata[METADATA_KEY])["media"]["image"] == "png"
    assert runner.invoke(app, ["validate", str(tmp_path)]).exit_code == 0
