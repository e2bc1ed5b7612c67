"""What stands between a prepared dataset and a wrong result: every table is checked against the SHA-256
its manifest recorded (bit rot, edits, copies), duplicate samples are refused, the manifest itself is
checked, runs are fingerprinted by file content, GT faults are named as data errors, and `show` helps."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.errors import FormatError
from i2pbench.reader import SampleReader, read_samples
from i2pbench.runplan import DataIndex
from i2pbench.store import DatasetWriter
from i2pbench.toy import toy_sample
from i2pbench.validate import validate_data


def write(root, samples, scene="room"):
    writer = DatasetWriter(root, "toy", "toy", "1", {"voxel": 0.015})
    with writer.scene(scene) as sw:
        for s in samples:
            sw.add(s)


@pytest.fixture
def data(tmp_path):
    write(tmp_path / "data", [toy_sample(k, frame=k) for k in range(2)])
    return tmp_path / "data"


def points_byte_range(path) -> tuple[int, int]:
    """[start, end) of the `points` column chunk of a cloud table's first row group."""
    meta = pq.ParquetFile(path).metadata
    names = [meta.schema.column(k).path for k in range(meta.num_columns)]
    chunk = meta.row_group(0).column(names.index("points"))
    start = chunk.dictionary_page_offset or chunk.data_page_offset
    return start, start + chunk.total_compressed_size


def test_single_bit_flips_in_the_points_are_refused(data, tmp_path):
    """40 of 40 single-bit flips in a cloud's points used to decode into points off by up to 5 m; each
    is now refused with the file's name by the reader (run, evaluate, inspect) before any is decoded."""
    cloud = data / "toy" / "room" / "clouds-00000.parquet"
    start, end = points_byte_range(cloud)
    rng = np.random.default_rng(0)
    original = cloud.read_bytes()
    for k in range(40):
        copy = tmp_path / f"flip{k}"
        shutil.copytree(data, copy)
        damaged = bytearray(original)
        damaged[rng.integers(start + 64, end)] ^= 1 << int(rng.integers(0, 8))  # past the page header: the values
        target = copy / "toy" / "room" / "clouds-00000.parquet"
        target.write_bytes(bytes(damaged))
        with pytest.raises(FormatError, match=r"clouds-00000.parquet: SHA-256 differs from the one .*manifest.json recorded"):
            list(SampleReader(copy))
    result = CliRunner().invoke(app, ["inspect", str(tmp_path / "flip0")])
    assert result.exit_code == 1 and "clouds-00000.parquet: SHA-256 differs" in result.output and "Traceback" not in result.output


def test_runs_are_fingerprinted_by_file_content(data, tmp_path):
    index = DataIndex(data)
    before = index.fingerprint("toy", "room")
    assert DataIndex(data).fingerprint("toy", "room") == before
    other = tmp_path / "other"
    write(other, [toy_sample(k + 5, frame=k) for k in range(2)])  # same names, other content
    assert DataIndex(other).fingerprint("toy", "room") != before
    part = data / "toy" / "room" / "part-00000.parquet"
    pq.write_table(pq.read_table(part), part)  # same rows, other bytes, manifest not updated
    with pytest.raises(FormatError, match="part-00000.parquet: SHA-256 differs"):
        DataIndex(data).fingerprint("toy", "room")


def test_a_part_copied_under_another_name_is_refused(data):
    room = data / "toy" / "room"
    shutil.copy(room / "part-00000.parquet", room / "part-00001.parquet")
    with pytest.raises(FormatError, match=r"part-00001.parquet: not listed in .*manifest.json"):
        list(SampleReader(data))
    (data / "toy" / "manifest.json").unlink()  # no manifest to tell: the duplicate ids give it away
    with pytest.raises(FormatError, match=r"part-00001.parquet: sample toy/room/seq-01/0 is also in .*part-00000.parquet: duplicate sample ids"):
        list(SampleReader(data))
    assert any("duplicate sample_id" in e for e in validate_data(data).errors)


@pytest.mark.parametrize(("text", "message"), [
    ("{not json", r"manifest.json: not valid JSON"),
    ('{"format_version": 3, "scenes": {}}', r"manifest.json: format_version 3; this i2pbench reads 1 and 2"),
    ('["a list"]', r"manifest.json: not an i2pbench manifest"),
])
def test_a_bad_manifest_is_named(data, text, message):
    (data / "toy" / "manifest.json").write_text(text)
    result = CliRunner().invoke(app, ["validate", str(data)])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert any(re.search(message, e) for e in validate_data(data).errors)
    with pytest.raises(FormatError, match=message):
        list(SampleReader(data))


def test_both_readable_manifest_versions_are_accepted(data):
    manifest = json.loads((data / "toy" / "manifest.json").read_text())
    for version in (1, 2):
        (data / "toy" / "manifest.json").write_text(json.dumps({**manifest, "format_version": version}))
        assert len(read_samples(data)) == 2


def test_a_non_rigid_gt_is_a_data_error_in_validate(tmp_path):
    sheared, nan = toy_sample(0, frame=0), toy_sample(1, frame=1)
    sheared.T_cam_from_cloud = sheared.T_cam_from_cloud @ np.diag([1.0, 1.02, 1.0, 1.0])
    nan.T_cam_from_cloud = nan.T_cam_from_cloud.copy()
    nan.T_cam_from_cloud[1, 3] = np.inf
    write(tmp_path, [sheared, nan])
    errors = validate_data(tmp_path).errors
    for sid in ("toy/room/seq-01/0", "toy/room/seq-01/1"):
        assert any(f"sample {sid}: data error: sample {sid}: its ground-truth T_cam_from_cloud is not a finite rigid transform" in e for e in errors), errors


def test_a_near_identity_gt_is_reported(tmp_path):
    sample = toy_sample(0)
    cam = sample.points.astype(np.float64) @ sample.T_cam_from_cloud[:3, :3].T + sample.T_cam_from_cloud[:3, 3]
    sample.points, sample.T_cam_from_cloud = cam.astype(np.float32), np.eye(4)  # the cloud in the camera's own frame
    write(tmp_path, [sample])
    assert any("the GT pose is within 1.0 degree and 1 cm of the identity" in e for e in validate_data(tmp_path).errors)


def test_show_creates_the_folder_and_suggests_ids(data, tmp_path):
    out = tmp_path / "new" / "folder" / "s.png"
    result = CliRunner().invoke(app, ["show", str(data), "toy/room/seq-01/1", "--out", str(out)])
    assert result.exit_code == 0 and out.read_bytes()[:4] == b"\x89PNG"
    wrong = CliRunner().invoke(app, ["show", str(data), "toy/room/seq-1/1", "--out", str(out)])
    assert wrong.exit_code == 1 and "sample toy/room/seq-1/1 not found" in wrong.output
    assert "2 samples there, e.g. toy/room/seq-01/1, toy/room/seq-01/0" in wrong.output
