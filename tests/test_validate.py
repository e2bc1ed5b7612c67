"""`validate` finds each kind of fault and names the sample or file."""

from __future__ import annotations


import numpy as np
import pyarrow.parquet as pq
from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.store import DatasetWriter
from i2pbench.toy import toy_sample
from i2pbench.validate import validate_data


def write(root, samples):
    writer = DatasetWriter(root, "toy", "toy", "1", {})
    with writer.scene("room") as sw:
        for s in samples:
            sw.add(s)


def test_clean_data_passes_and_cli_exits_zero(tmp_path):
    write(tmp_path, [toy_sample(k, frame=k) for k in range(2)])
    report = validate_data(tmp_path)
    assert report.ok and report.samples == 2 and not report.warnings
    result = CliRunner().invoke(app, ["validate", str(tmp_path)])
    assert result.exit_code == 0 and "2 samples" in result.output


def test_each_fault_is_named(tmp_path):
    bad_pose, bad_overlap, bad_k, empty = (toy_sample(k, frame=k) for k in range(4))
    bad_pose.T_cam_from_cloud = bad_pose.T_cam_from_cloud.copy()
    bad_pose.T_cam_from_cloud[0, 0] = np.nan
    bad_overlap.overlap = 0.5
    bad_k.intrinsics = bad_k.intrinsics.copy()
    bad_k.intrinsics[0, 0] = -1
    empty.points, empty.colors = empty.points[:0], empty.colors[:0]
    write(tmp_path, [bad_pose, bad_overlap, bad_k, empty])
    errors = "\n".join(validate_data(tmp_path).errors)
    assert "toy/room/seq-01/0: data error: sample toy/room/seq-01/0: its ground-truth T_cam_from_cloud is not a finite rigid transform" in errors
    assert "toy/room/seq-01/1: stored overlap 0.5000 differs from recomputed 1.0000" in errors
    assert "toy/room/seq-01/2: focal lengths must be positive" in errors
    assert "toy/room/seq-01/3: the cloud is empty" in errors
    result = CliRunner().invoke(app, ["validate", str(tmp_path)])
    assert result.exit_code == 1


def test_dangling_cloud_reference_and_unused_cloud(tmp_path):
    write(tmp_path, [toy_sample(0, frame=0), toy_sample(1, frame=1)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    table = pq.read_table(part)
    ids = table["cloud_id"].to_pylist()
    table = table.set_column(table.schema.get_field_index("cloud_id"), table.schema.field("cloud_id"), [[ids[0], "0123456789abcdef"]])
    pq.write_table(table, part)
    report = validate_data(tmp_path)
    assert any("toy/room/seq-01/1: cloud 0123456789abcdef is in no cloud table of the scene" in e for e in report.errors)
    assert any(f"1 clouds no sample refers to, e.g. {ids[1]}" in w for w in report.warnings)


def test_manifest_hash_mismatch_and_missing_manifest(tmp_path):
    write(tmp_path, [toy_sample(0)])
    part = tmp_path / "toy" / "room" / "part-00000.parquet"
    table = pq.read_table(part)
    pq.write_table(table, part)  # same rows, different bytes
    errors = validate_data(tmp_path).errors
    assert any("SHA-256 differs" in e and "part-00000.parquet" in e for e in errors)
    (tmp_path / "toy" / "manifest.json").unlink()
    report = validate_data(tmp_path)
    assert report.ok and any("no manifest.json" in w for w in report.warnings)


def test_edges_must_name_existing_segments(tmp_path):
    from i2pbench.sample import edges_array

    sample = toy_sample(0)
    sample.seg2d = np.ones(sample.image.shape[:2], np.uint16)
    sample.seg3d = np.zeros(len(sample.points), np.int32)
    sample.edges = edges_array([1, 5], [0, 0], [0.5, 0.5])
    write(tmp_path, [sample])
    assert any("edges name segments that do not exist, e.g. (5, 0)" in e for e in validate_data(tmp_path).errors)


def test_inspect_prints_counts(tmp_path):
    write(tmp_path, [toy_sample(k, frame=k, split=s) for k, s in enumerate(["train", "test", "test"])])
    result = CliRunner().invoke(app, ["inspect", str(tmp_path)])
    assert result.exit_code == 0
    rows = [line for line in result.output.splitlines() if line.startswith("| toy")]
    assert len(rows) == 2 and "|         2 |" in rows[0] + rows[1] and "20000" in rows[0]


def test_show_writes_png(tmp_path):
    write(tmp_path, [toy_sample(0)])
    out = tmp_path / "s.png"
    result = CliRunner().invoke(app, ["show", str(tmp_path), "toy/room/seq-01/0", "--out", str(out)])
    assert result.exit_code == 0 and out.read_bytes()[:4] == b"\x89PNG"
    missing = CliRunner().invoke(app, ["show", str(tmp_path), "toy/room/seq-01/7", "--out", str(out)])
    assert missing.exit_code == 1 and "toy/room/seq-01/7" in missing.output


def test_missing_data_root_is_a_clear_error(tmp_path):
    missing = tmp_path / "nowhere"
    for args in (["validate", str(missing)], ["inspect", str(missing)], ["show", str(missing), "a/b/c/0", "--out", str(tmp_path / "x.png")]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 1 and "nowhere: no such data root" in result.output, args
