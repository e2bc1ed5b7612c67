"""`prepare` and `segment` on every executor write the same files: on Ray every scene is one task that
writes its own temporary parts (the driver commits them), elsewhere fragments or scenes are the tasks."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import indoor_fixtures as fx
from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.errors import ConversionError
from i2pbench.executor import ExecutorConfig
from i2pbench.segment import annotator_factory
from i2pbench.segment.rewrite import segment_dataset
from i2pbench.store import read_manifest, sha256_file

CONFIG = PrepareConfig(fragment_frames=3, voxel=0.03, segmenter="slic")


def file_digests(root: Path) -> dict[str, str]:
    """SHA-256 of every Parquet file under a data root (relative path -> digest)."""
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(root.rglob("*.parquet"))}


def manifest_entries(root: Path) -> dict:
    return read_manifest(root / "7scenes")["scenes"]


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    fx.write_7scenes(root, "hall", {1: "train", 2: "test"}, frames=3)
    fx.write_7scenes(root, "annex", {1: "test"}, frames=3, seed=4)
    return root


@pytest.fixture(scope="module")
def local(raw, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    prepare(CONVERTERS.get("7scenes")(raw), out, CONFIG, progress=False, annotator=annotator_factory("slic"))
    return out


def test_prepare_on_ray_writes_what_local_writes(raw, local, tmp_path):
    pytest.importorskip("ray")
    summary = prepare(CONVERTERS.get("7scenes")(raw), tmp_path, CONFIG, progress=False, executor=ExecutorConfig("ray", 2), annotator=annotator_factory("slic"))
    assert summary.n_samples == 9 and sorted(summary.written) == ["annex", "hall"]
    assert file_digests(tmp_path) == file_digests(local) and len(file_digests(local)) == 4
    assert manifest_entries(tmp_path) == manifest_entries(local)
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]  # no temporary file left behind


def test_prepare_on_ray_stops_at_a_bad_frame_under_strict(raw, tmp_path):
    pytest.importorskip("ray")
    broken = tmp_path / "raw"
    shutil.copytree(raw, broken)
    (broken / "hall" / "seq-01" / "frame-000001.pose.txt").unlink()
    strict = PrepareConfig(fragment_frames=3, voxel=0.03, strict=True)
    with pytest.raises(ConversionError, match=r"--strict: hall/seq-01 frame 1 .*frame-000001.pose.txt.*missing_pose"):
        prepare(CONVERTERS.get("7scenes")(broken), tmp_path / "out", strict, progress=False, executor=ExecutorConfig("ray", 2))
    assert list(read_manifest(tmp_path / "out" / "7scenes")["scenes"]) == ["annex"]  # the scene before it is committed
    assert not list((tmp_path / "out").rglob("hall/*")) and not [p for p in (tmp_path / "out").rglob(".*") if p.is_file()]


@pytest.mark.parametrize("executor", ["process", "ray"])
def test_segment_on_executors_writes_what_local_writes(raw, local, tmp_path, executor):
    if executor == "ray":
        pytest.importorskip("ray")
    one, many = tmp_path / "one", tmp_path / "many"
    shutil.copytree(local, one)
    shutil.copytree(local, many)
    a = segment_dataset(one, "felzenszwalb", raw_root=raw)
    b = segment_dataset(many, "felzenszwalb", raw_root=raw, executor=ExecutorConfig(executor, 2))
    assert a.samples == b.samples == 9 and a.from_raw == b.from_raw == 9
    assert file_digests(one) == file_digests(many) != file_digests(local)
    assert manifest_entries(one) == manifest_entries(many)
