"""`prepare` and `segment` on every executor write the same files: prepare's tasks are parts of a scene
(whole fragments) that each worker writes to its own temporary files and this process commits, so the
output is byte-identical to one worker; `segment`'s tasks are scenes. A killed prepare resumes."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

import indoor_fixtures as fx
from i2pbench.cli import app
from i2pbench.convert import CONVERTERS, PrepareConfig, pipeline
from i2pbench.convert.pipeline import prepare
from i2pbench.errors import ConversionError
from i2pbench.executor import ExecutorConfig
from i2pbench.segment import annotator_factory
from i2pbench.segment.rewrite import segment_dataset
from i2pbench.store import read_manifest, sha256_file

# One-frame fragments, two images a part: hall (2 sequences of 3 frames) has 3 parts, the second across
# its sequences; annex has 2.
CONFIG = PrepareConfig(fragment_frames=1, voxel=0.03, segmenter="slic")
PART_IMAGES = 2


def file_digests(root: Path) -> dict[str, str]:
    """SHA-256 of every Parquet file under a data root (relative path -> digest)."""
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(root.rglob("*.parquet"))}


def manifest_entries(root: Path) -> dict:
    return read_manifest(root / "7scenes")["scenes"]


def temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob(".*") if p.is_file()]


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    fx.write_7scenes(root, "hall", {1: "train", 2: "test"}, frames=3)
    fx.write_7scenes(root, "annex", {1: "test"}, frames=3, seed=4)
    return root


@pytest.fixture(scope="module")
def local(raw, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(pipeline, "PART_IMAGES", PART_IMAGES)
        summary = prepare(CONVERTERS.get("7scenes")(raw), out, CONFIG, progress=False, annotator=annotator_factory("slic"))
    assert (summary.tasks, summary.workers) == (5, 1)
    return out


@pytest.mark.parametrize("executor", ["process", "ray"])
def test_prepare_on_two_workers_writes_what_one_writes(raw, local, tmp_path, monkeypatch, executor):
    if executor == "ray":
        pytest.importorskip("ray")
    monkeypatch.setattr(pipeline, "PART_IMAGES", PART_IMAGES)
    summary = prepare(CONVERTERS.get("7scenes")(raw), tmp_path, CONFIG, progress=False, executor=ExecutorConfig(executor, 2), annotator=annotator_factory("slic"))
    assert summary.n_samples == 9 and sorted(summary.written) == ["annex", "hall"]
    assert summary.tasks == 5 and 1 <= summary.workers <= 2
    digests = file_digests(tmp_path)
    assert digests == file_digests(local)
    assert sorted(digests) == sorted(f"7scenes/{scene}/{stem}-{k:05d}.parquet" for scene, n in (("annex", 2), ("hall", 3)) for stem in ("clouds", "part") for k in range(n))
    assert manifest_entries(tmp_path) == manifest_entries(local)
    assert not temporaries(tmp_path)


@pytest.mark.parametrize("executor", ["process", "ray"])
def test_prepare_on_workers_stops_at_a_bad_frame_under_strict(raw, tmp_path, monkeypatch, executor):
    if executor == "ray":
        pytest.importorskip("ray")
    monkeypatch.setattr(pipeline, "PART_IMAGES", PART_IMAGES)
    broken = tmp_path / "raw"
    shutil.copytree(raw, broken)
    (broken / "hall" / "seq-02" / "frame-000001.pose.txt").unlink()  # in hall's third part: its first two are written
    strict = PrepareConfig(fragment_frames=1, voxel=0.03, strict=True)
    with pytest.raises(ConversionError, match=r"--strict: hall/seq-02 frame 1 .*frame-000001.pose.txt.*missing_pose"):
        prepare(CONVERTERS.get("7scenes")(broken), tmp_path / "out", strict, progress=False, executor=ExecutorConfig(executor, 2))
    assert list(read_manifest(tmp_path / "out" / "7scenes")["scenes"]) == ["annex"]  # the scene before it is committed
    assert not list((tmp_path / "out").rglob("hall/*")) and not temporaries(tmp_path / "out")


KILLED_RUN = """
    import os, signal, sys
    from i2pbench.convert import CONVERTERS, PrepareConfig, pipeline
    from i2pbench.executor import ExecutorConfig
    from i2pbench.store import DatasetWriter

    commit = DatasetWriter.commit

    def commit_once_then_die(self, staged):
        if self.manifest["scenes"]:  # the second scene: every part of it is written, the third's are running
            os.kill(os.getpid(), signal.SIGKILL)
        commit(self, staged)

    if __name__ == "__main__":
        pipeline.PART_IMAGES = {part_images}
        DatasetWriter.commit = commit_once_then_die
        config = PrepareConfig(fragment_frames=1, voxel=0.03)
        pipeline.prepare(CONVERTERS.get("7scenes")(sys.argv[1]), sys.argv[2], config, progress=False, executor=ExecutorConfig("process", 2))
"""


def test_a_killed_prepare_leaves_no_partial_part_and_the_rerun_finishes(raw, tmp_path, monkeypatch):
    """SIGKILL of the process that commits, while two workers write parts: the scene committed before is
    kept, the others have no part and no manifest entry; the rerun reuses the first, removes the
    temporary files and writes the same bytes as a run never interrupted."""
    three = tmp_path / "raw"
    shutil.copytree(raw, three)
    fx.write_7scenes(three, "zoo", {1: "train", 2: "test"}, frames=3, seed=7)
    script = tmp_path / "killed_run.py"
    script.write_text(textwrap.dedent(KILLED_RUN.format(part_images=PART_IMAGES)))
    out = tmp_path / "out"
    killed = subprocess.run([sys.executable, str(script), str(three), str(out)], capture_output=True, text=True, timeout=300)
    assert killed.returncode == -9, killed.stderr
    assert list(read_manifest(out / "7scenes")["scenes"]) == ["annex"]
    assert not list(out.rglob("hall/*.parquet")) and not list(out.rglob("zoo/*.parquet"))
    assert len(temporaries(out / "7scenes" / "hall")) == 6  # its 3 parts' sample and cloud tables, not renamed
    monkeypatch.setattr(pipeline, "PART_IMAGES", PART_IMAGES)
    config = PrepareConfig(fragment_frames=1, voxel=0.03)
    summary = prepare(CONVERTERS.get("7scenes")(three), out, config, progress=False)
    assert summary.reused == ["annex"] and sorted(summary.written) == ["hall", "zoo"] and summary.tasks == 6
    reference = tmp_path / "reference"
    prepare(CONVERTERS.get("7scenes")(three), reference, config, progress=False)
    assert file_digests(out) == file_digests(reference) and len(file_digests(out)) == 16
    assert manifest_entries(out) == manifest_entries(reference) and not temporaries(out)


def test_prepare_says_how_many_tasks_ran_on_how_many_workers(raw, tmp_path):
    """Without --executor, --workers 3 runs on worker processes; the two scenes make two tasks (3-frame
    sequences: less than a part each), so the third worker is said to have had nothing to do."""
    result = CliRunner().invoke(app, ["prepare", "7scenes", "--raw", str(raw), "--out", str(tmp_path / "out"), "--quiet", "--voxel", "0.03", "--workers", "3"])
    assert result.exit_code == 0, result.output
    assert "2 task(s) (parts of at least 20 image frames, whole fragments) ran on" in result.output and "(process)" in result.output
    assert "warning: --workers 3 exceeds the 2 task(s): at most 2 worker(s) had work" in result.output
    local = CliRunner().invoke(app, ["prepare", "7scenes", "--raw", str(raw), "--out", str(tmp_path / "local"), "--quiet", "--voxel", "0.03", "--executor", "local", "--workers", "2"])
    assert "ran on 1 worker(s) (local)" in local.output and "--executor local runs every task in this process: --workers 2 is ignored" in local.output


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
