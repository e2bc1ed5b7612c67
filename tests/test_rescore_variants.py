"""A metric variant needs no re-run: `i2pbench score RUN --rre/--rr-rule/--averaging/--rr-threshold-method`
re-scores the stored predictions of a RUN, and `report` then shows the variant in force."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from test_runner import protocol_file, write_toy
from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.protocol import load_protocol
from i2pbench.reports.run_data import load_run
from i2pbench.reports.contents import all_tables
from i2pbench.runner import run_benchmark


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """identity-prior on the toy data, prior 5 deg / 10 cm: RMSE above 5 cm everywhere, so RR 0 as MATR scores it."""
    root = tmp_path_factory.mktemp("variants")
    protocol = load_protocol(protocol_file(root / "p.toml", rotation=5.0, translation=0.1))
    result = run_benchmark(protocol, write_toy(root / "data"), root / "run", ["identity-prior"], isolated=False)
    assert result.results["RR"].sum() == 0
    return root / "run"


def test_score_takes_every_variant_option(run_dir, tmp_path):
    out = tmp_path / "kitti-like"
    cli = CliRunner().invoke(app, ["score", str(run_dir), "--out", str(out), "--rr-rule", "rte_rre", "--rr-rte", "0.5", "--rr-rre", "20", "--rre", "euler_sum", "--averaging", "pairs"])
    assert cli.exit_code == 0, cli.output
    results = pd.read_parquet(out / "results.parquet")
    expected = (results["RTE"] < 0.5) & (results["RRE_euler"] < 20)
    assert expected.any() and (results["RR"] == expected.astype(float)).all() and (results["rr_threshold"] == 0.5).all()
    assert (results["RRE_euler"] >= results["RRE"] - 1e-9).all()  # |a| + |b| + |c| is never below the rotation angle
    summary = json.loads((out / "summary.json").read_text())
    evaluation = summary["protocol"]["evaluation"]
    assert (evaluation["rr_definition"], evaluation["rre_definition"], evaluation["averaging"]) == ("rte_rre", "euler_sum", "pairs")
    pooled = summary["methods"]["identity-prior"]["pooled"]
    assert pooled["RR"] == pytest.approx(results["RR"].mean())  # pairs: the mean over every pair of both cells
    assert pooled["RRE"] == pytest.approx(results.loc[results["RR"] == 1, "RRE_euler"].mean())
    assert "rr_definition = rte_rre" in summary["definitions"]["variant"]

    strict = tmp_path / "per-method"
    cli = CliRunner().invoke(app, ["score", str(run_dir), "--out", str(strict), "--rr-threshold-method", "identity-prior=1.0", "--rr-threshold-method", "other=0.01"])
    assert cli.exit_code == 0, cli.output
    results = pd.read_parquet(strict / "results.parquet")
    assert (results["rr_threshold"] == 1.0).all() and (results["RR"] == (results["RMSE"] < 1.0).astype(float)).all() and results["RR"].sum() > 0
    bad = CliRunner().invoke(app, ["score", str(run_dir), "--out", str(tmp_path / "x"), "--rr-threshold-method", "identity-prior"])
    assert bad.exit_code != 0 and "LABEL=METRES" in bad.output


def test_report_captions_show_the_variant_after_a_rescore(run_dir):
    cli = CliRunner().invoke(app, ["score", str(run_dir), "--rre", "euler_sum", "--averaging", "pairs"])
    assert cli.exit_code == 0, cli.output
    run = load_run(run_dir)
    for table in all_tables(run):
        assert "rre_definition = euler_sum" in table.settings["Metrics"] and "averaging = pairs" in table.settings["Metrics"]
    cross = next(t for t in all_tables(run) if t.name == "cross_scene")
    assert "AVG: the mean over all test pairs" in cross.caption
    assert run.protocol_eval_config().rre_definition == "geodesic"  # the protocol's own settings stay as run
    np.testing.assert_array_equal(run.results["RR"], 0.0)  # RMSE rule unchanged: still nothing registered
