"""A run on any prepared data without a protocol file: `i2pbench run --data DATA --test DATASET/SCENE`
(the generic protocol), on toy data (always) and on the real TUM fr1_rpy sequence (../shared/realdata)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.errors import ConfigError, NotFoundError
from i2pbench.generic_protocol import generic_protocol, parse_tests
from i2pbench.protocol import Selection

from test_runner import write_toy


def run_cli(*args: str):
    return CliRunner().invoke(app, ["run", *args, "--no-progress"])


def test_tests_name_scenes_or_whole_datasets():
    assert parse_tests(["tum/fr1_rpy", "tum/fr1_xyz", "7scenes"]) == {"tum": ["fr1_rpy", "fr1_xyz"], "7scenes": []}
    assert parse_tests(["toy/a", "toy"]) == {"toy": []}  # the whole dataset wins over one of its scenes
    with pytest.raises(ConfigError, match="DATASET/SCENE"):
        parse_tests(["toy/a/b"])


def test_the_generic_protocol_trains_on_the_train_split_and_names_its_tests(tmp_path):
    data = write_toy(tmp_path / "data")
    protocol = generic_protocol(data, ["toy/b"])
    assert protocol.name == "generic" and [c.name for c in protocol.cells] == ["toy"]
    assert protocol.cells[0].train == [Selection("toy", splits=["train"])]
    assert [(t.dataset, t.scene, t.splits) for t in protocol.cells[0].test] == [("toy", "b", ["test"])]
    assert "toy/b" in protocol.description
    with pytest.raises(NotFoundError, match="kitti"):
        generic_protocol(data, ["kitti/00"])


def test_run_tests_one_scene_with_the_given_prior_and_threshold(tmp_path):
    data = write_toy(tmp_path / "data")
    done = run_cli("--data", str(data), "--methods", "identity-prior,oracle", "--test", "toy/b", "--prior-noise", "5,0.1", "--rr-threshold", "0.1", "--out", str(tmp_path / "run"))
    assert done.exit_code == 0, done.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    protocol = summary["protocol"]
    assert protocol["name"] == "generic" and [t["key"] for t in protocol["tests"]["toy"]] == ["toy/b"]
    assert (protocol["prior"]["rotation_deg"], protocol["prior"]["translation_m"], protocol["evaluation"]["rr_threshold"]) == (5.0, 0.1, 0.1)
    assert summary["methods"]["oracle"]["cells"]["toy"]["overall"]["RR"] == 1.0


def test_run_without_test_takes_every_test_scene_and_the_report_names_the_protocol(tmp_path):
    data = write_toy(tmp_path / "data")
    done = run_cli("--data", str(data), "--methods", "identity-prior", "--out", str(tmp_path / "run"))
    assert done.exit_code == 0, done.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [t["key"] for t in summary["protocol"]["tests"]["toy"]] == ["toy/a", "toy/b"]
    reported = CliRunner().invoke(app, ["report", str(tmp_path / "run"), "--no-figures"])
    assert reported.exit_code == 0, reported.output
    assert "- **Protocol**: generic: no protocol file (`run --test`): test every test-split scene of toy;" in (tmp_path / "run" / "report" / "report.md").read_text()


def test_a_protocol_and_tests_together_are_refused(tmp_path):
    data = write_toy(tmp_path / "data")
    done = run_cli("--protocol", "demo", "--test", "toy/b", "--data", str(data), "--methods", "identity-prior", "--out", str(tmp_path / "run"))
    assert done.exit_code == 2 and "not both" in done.output


def test_render_match_on_the_real_tum_fr1_rpy_sequence(realdata, tmp_path):
    raw = realdata / "tum_rgbd" / "gpu_odometry_fr1_rpy"
    prepared = CliRunner().invoke(app, ["prepare", "tum", "--raw", str(raw), "--out", str(tmp_path / "data"), "--stride", "25", "--quiet"])
    assert prepared.exit_code == 0, prepared.output
    done = run_cli("--data", str(tmp_path / "data"), "--methods", "render-match", "--test", "tum/freiburg1_rpy", "--max-samples", "2", "--out", str(tmp_path / "run"))
    assert done.exit_code == 0, done.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    overall = summary["methods"]["render-match"]["cells"]["tum"]["overall"]
    assert summary["protocol"]["name"] == "generic" and [t["key"] for t in summary["protocol"]["tests"]["tum"]] == ["tum/freiburg1_rpy"]
    assert overall["n_samples"] == 2 and 0.0 <= overall["RR"] <= 1.0 and overall["IR"] > 0  # render-match answered on real frames
