"""The demo end to end on a tiny synthetic set: every stage runs, the numbers are the expected ones,
and a rerun reuses the finished stages."""

from __future__ import annotations

from dataclasses import replace

import pandas as pd
import pytest

from i2pbench.demo import DemoConfig, run_demo

pytestmark = pytest.mark.e2e

TINY = DemoConfig(scenes=1, frames=8, fragment_frames=4, stride=2)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    lines: list[str] = []
    result = run_demo(out, TINY, echo=lines.append, progress=False)
    return out, result, lines


def test_demo_writes_every_stage(demo):
    out, result, lines = demo
    for folder in ("raw", "data", "run", "report"):
        assert (out / folder).is_dir()
    assert result.reused == []
    assert [line.split(":")[0] for line in lines if line.startswith("[")] == ["[1/4] raw", "[2/4] data", "[3/4] run", "[4/4] report"]
    assert (out / "report" / "report.md").is_file() and (out / "report" / "tables.tex").is_file()
    assert any(p.name.startswith("compare_") for p in result.figures) and any(p.name.startswith("segments_") for p in result.figures)


def test_demo_numbers(demo):
    out, result, _ = demo
    results = pd.read_parquet(out / "run" / "results.parquet")
    main = results[results["prior_level"] == "main"]
    oracle = main[main["method"] == "oracle"]
    identity = results[results["method"] == "identity-prior"]
    assert len(oracle) > 0 and oracle["RR"].mean() == 1.0  # GT matches with 1 px noise, 20 % outliers
    assert oracle["IR_depth"].mean() == pytest.approx(0.8, abs=0.05)  # the oracle's 20 % wrong points
    assert (oracle["IR"] <= oracle["IR_depth"]).all()  # MATR's IR also counts pixels nudged onto depth holes
    zero = identity[(identity["prior_rotation_deg"] == 0) & (identity["prior_translation_m"] == 0)]
    assert zero["RR"].mean() == 1.0  # a zero-noise prior is the GT pose
    assert identity.loc[identity["prior_level"] == "main", "RR"].mean() < 1.0  # 5 deg / 10 cm is not
    markdown = (out / "report" / "tables" / "cross_scene.md").read_text()
    assert f"{oracle['IR'].mean():.3f}" in markdown  # one test scene: AVG = the scene mean = the mean


def test_demo_rerun_reuses_finished_stages(demo):
    out, _, _ = demo
    before = pd.read_parquet(out / "run" / "results.parquet")
    again = run_demo(out, TINY, echo=lambda _: None, progress=False)
    assert again.reused == ["raw", "data", "run"]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "run" / "results.parquet"), before)
    fewer = run_demo(out, replace(TINY, methods=("oracle",)), echo=lambda _: None, progress=False)
    assert fewer.reused == ["raw", "data"]  # a changed method list reruns only the run stage
    assert set(pd.read_parquet(out / "run" / "results.parquet")["method"]) == {"oracle"}


def test_demo_settings_are_checked():
    from i2pbench.demo import checked_segmenter
    from i2pbench.errors import PluginError

    with pytest.raises(ValueError, match="fragment_frames"):
        DemoConfig(frames=8, fragment_frames=12)
    with pytest.raises(ValueError, match="at least one method"):
        DemoConfig(methods=())
    assert checked_segmenter(None) is None and checked_segmenter("slic") == "slic"
    with pytest.raises(PluginError, match="no-such-segmenter"):
        checked_segmenter("no-such-segmenter")
