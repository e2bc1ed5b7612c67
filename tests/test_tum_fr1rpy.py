"""The real TUM fr1_rpy sequence of ../shared/realdata as a sequence that trains and tests (`prepare tum
--train-frames`, the `tum-fr1rpy` protocol): the shipped weights fine-tuned on its first 100 frames and
scored on the other 50 beside render-match and identity-prior. Skips when ../shared is absent."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.reader import SampleReader

METHODS = "identity-prior,render-match,matr"
# Measured (docs/methods/matr.md, "On a real sequence"): matr IR 0.110, RR 0.222 at 10 cm; render-match RR 1.
MATR_IR_FLOOR = 0.05  # the untrained network's IR is about 0.001: the fine-tuned weights must match real frames


def test_the_real_sequence_trains_on_its_first_frames_and_tests_on_the_rest(realdata, tmp_path, one_torch_thread):
    raw = realdata / "tum_rgbd" / "gpu_odometry_fr1_rpy"
    data, run = tmp_path / "data", tmp_path / "run"
    prepared = CliRunner().invoke(app, ["prepare", "tum", "--raw", str(raw), "--out", str(data), "--train-frames", "100", "--fragment-frames", "25", "--stride", "5", "--quiet"])
    assert prepared.exit_code == 0, prepared.output
    fused = {split: [s.source["cloud"]["fused_frames"] for s in SampleReader(data, splits=[split])] for split in ("train", "test")}
    assert (len(fused["train"]), len(fused["test"])) == (18, 9)
    assert max(map(max, fused["train"])) < 100 <= min(map(min, fused["test"]))  # no fragment mixes the two ranges
    done = CliRunner().invoke(app, ["run", "--protocol", "tum-fr1rpy", "--data", str(data), "--methods", METHODS, "--out", str(run), "--no-progress"])
    assert done.exit_code == 0, done.output
    summary = json.loads((run / "summary.json").read_text())
    rr = {m: summary["methods"][m]["cells"]["fr1_rpy"]["overall"]["RR"] for m in METHODS.split(",")}
    ir = summary["methods"]["matr"]["cells"]["fr1_rpy"]["overall"]["IR"]
    assert rr["identity-prior"] == 0.0  # 5 deg / 10 cm is beyond 10 cm of RMSE on every test pair
    assert rr["render-match"] >= 0.8, rr
    assert ir >= MATR_IR_FLOOR, ir
