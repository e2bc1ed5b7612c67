"""Report tables and figures on RUN directories built by hand with known per-sample values."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from report_fixtures import EVAL, block_values, cell_entry, row, write_run

from i2pbench.geometry import invert
from i2pbench.predictions import Prediction, write_predictions
from i2pbench.reports.build import parse_formats, write_report
from i2pbench.reports.contents import all_tables
from i2pbench.reports.figures import recall_at, rr_vs_prior_noise, rr_vs_threshold
from i2pbench.reports.latex import escape, render_latex
from i2pbench.reports.markdown import render_markdown
from i2pbench.reports.run_data import RunFormatError, load_run
from i2pbench.reports.tables import SceneStats, cross_scene_table, per_dataset_table, pose_error_tables, runtime_table
from i2pbench.runfiles import RunFiles


@pytest.fixture()
def run_dir(tmp_path):
    """Cell C tested on fire and heads; three methods with known per-sample values (2 samples a scene).

    good: IR 0.6/0.8 on fire (mean 0.7), 0.5/0.5 on heads; all registered; RTE 0.02 / 0.01.
    weak: IR 0.2/0.4 on fire (0.3), 0.6/0.6 on heads (beats good there); half registered; RTE 0.005 (best).
    oracle: IR 1.0, RMSE 0, RTE 0: must never be bold.
    """
    rows = []
    for f, (ir, rmse) in enumerate([(0.6, 0.01), (0.8, 0.02)]):
        rows.append(row("matr_like", "C", "fire", f, ir, rmse, RTE=0.02, runtime=0.2, time_backbone_s=0.15, time_matching_s=0.05))
    for f in range(2):
        rows.append(row("matr_like", "C", "heads", f, 0.5, 0.01, RTE=0.01, runtime=0.2, time_backbone_s=0.15, time_matching_s=0.05))
    for f, (ir, rmse) in enumerate([(0.2, 0.01), (0.4, 0.2)]):
        rows.append(row("weak", "C", "fire", f, ir, rmse, RTE=0.005, runtime=0.05, time_backbone_s=0.05, time_matching_s=np.nan))
    for f, (ir, rmse) in enumerate([(0.6, 0.01), (0.6, np.nan)]):
        rows.append(row("weak", "C", "heads", f, ir, rmse, RTE=0.005, runtime=0.05, time_backbone_s=0.05, time_matching_s=np.nan))
    for scene in ("fire", "heads"):
        for f in range(2):
            rows.append(row("oracle", "C", scene, f, 1.0, 0.0, RRE=0.0, RTE=0.0, runtime=0.01, time_backbone_s=np.nan, time_matching_s=np.nan))
    return write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire", "heads"])])


def test_cross_scene_table_values_labels_avg_and_bold(run_dir):
    run = load_run(run_dir)
    table = cross_scene_table(run, SceneStats(run))
    ir, values = block_values(table, "IR")
    assert [c.label for c in ir.columns] == ["C→F", "C→H", "AVG"]
    assert values["matr_like"] == pytest.approx([0.7, 0.5, 0.6])
    assert values["weak"] == pytest.approx([0.3, 0.6, 0.45])
    assert values["oracle"] == pytest.approx([1.0, 1.0, 1.0])
    for vals in values.values():  # AVG column = mean of the scene columns
        assert vals[-1] == pytest.approx(np.mean(vals[:-1]))
    best = ir.best()
    methods = [r.method for r in ir.rows]
    # Column-wise true best among non-oracle methods: good on F and AVG, weak on H; oracle never.
    assert [{methods[i] for i in b} for b in best] == [{"matr_like"}, {"weak"}, {"matr_like"}]
    rr, rr_values = block_values(table, "RR")
    assert rr_values["weak"] == pytest.approx([0.5, 0.5, 0.5])  # a failed registration counts 0
    assert rr_values["matr_like"] == pytest.approx([1.0, 1.0, 1.0])


def test_lower_is_better_for_pose_errors_and_runtime(run_dir):
    run = load_run(run_dir)
    pose = pose_error_tables(run, SceneStats(run))[0]
    block, values = block_values(pose, "fire")
    rte = [c.metric for c in block.columns].index("RTE")
    assert values["weak"][rte] == pytest.approx(0.005)  # registered pairs only
    methods = [r.method for r in block.rows]
    assert {methods[i] for i in block.best()[rte]} == {"weak"}  # lower RTE is better; oracle (0.0) excluded
    assert pose.name == "pose_errors_7scenes" and [b.corner for b in pose.blocks] == ["fire", "heads", "7scenes AVG"]

    timing = runtime_table(run)
    block = timing.blocks[0]
    assert [c.label for c in block.columns] == ["backbone", "matching", "All", "FPS", "first call"]
    values = {r.method: r.values[:4] for r in block.rows}
    assert values["matr_like"] == pytest.approx([150.0, 50.0, 200.0, 5.0])
    assert np.isnan(values["weak"][1])  # a stage the method lacks is N/A, not 0
    methods = [r.method for r in block.rows]
    best = [{methods[i] for i in b} for b in block.best()]
    assert best[2] == {"weak"} and best[3] == {"weak"}  # fastest total and highest FPS, oracle excluded


def _balanced(tex: str) -> bool:
    depth = 0
    for m in re.finditer(r"\\[{}]|[{}]", tex):
        token = m.group(0)
        if token in ("{", "}"):
            depth += 1 if token == "{" else -1
            if depth < 0:
                return False
    return depth == 0


def test_latex_is_balanced_escaped_and_bolds_the_best(tmp_path, run_dir):
    results = pd.read_parquet(run_dir / "results.parquet")
    results["method"] = results["method"].replace({"matr_like": "my_method & co 50% #1"})
    renamed = write_run(tmp_path / "renamed", results.to_dict("records"), [cell_entry("C", "chess", ["fire", "heads"])], methods=["my_method & co 50% #1", "weak", "oracle"])
    run = load_run(renamed)
    table = cross_scene_table(run, SceneStats(run))
    tex = render_latex(table)
    assert _balanced(tex)
    assert r"my\_method \& co 50\% \#1" in tex
    body = tex.replace(r"\_", "").replace(r"\&", "").replace(r"\%", "").replace(r"\#", "")
    assert "_" not in body and "#" not in body
    assert all("%" not in line[1:] for line in body.splitlines() if not line.startswith("%") and "resizebox" not in line)
    assert r"\toprule" in tex and r"\midrule" in tex and r"\bottomrule" in tex
    ir_row = next(line for line in tex.splitlines() if line.startswith(r"my\_method"))
    assert ir_row.count(r"\&") == 1 and ir_row.count("&") == 1 + 3  # the name's escaped & + three separators
    assert r"\textbf{0.700}" in ir_row and r"\textbf{0.600}" in ir_row  # F and AVG
    oracle_row = next(line for line in tex.splitlines() if line.startswith("oracle"))
    assert r"$^\dagger$" in oracle_row and r"\textbf" not in oracle_row
    assert r"C$\rightarrow$F" in tex
    assert "0.025 m" in tex  # the RR threshold comes from the run's definitions


def test_escape_specials():
    assert escape("a_b&c%d#e{f}g~h^i\\") == r"a\_b\&c\%d\#e\{f\}g\textasciitilde{}h\textasciicircum{}i\textbackslash{}"


def test_markdown_contains_numbers_bold_and_dagger(run_dir):
    run = load_run(run_dir)
    md = render_markdown(cross_scene_table(run, SceneStats(run)))
    assert "| C→F" in md and "**0.700**" in md and "0.300" in md
    oracle_lines = [line for line in md.splitlines() if line.startswith("| oracle†")]
    assert len(oracle_lines) == 2 and all("**" not in line for line in oracle_lines)
    assert "Inlier ratio (2D3D-MATR)" in md and "RMSE &lt; 0.025 m" in md  # definitions from summary.json


def test_csv_round_trips(tmp_path, run_dir):
    files = write_report(run_dir, tmp_path / "report", parse_formats("csv,markdown,latex"), figures=False)
    run = load_run(run_dir)
    tables = {t.name: t for t in all_tables(run)}
    for name, paths in files.tables.items():
        csv = next(p for p in paths if p.suffix == ".csv")
        back = pd.read_csv(csv)
        frame = tables[name].to_frame()
        assert list(back.columns) == list(frame.columns)
        np.testing.assert_allclose(back["value"].to_numpy(float), frame["value"].to_numpy(float), equal_nan=True)
        assert back["best"].tolist() == frame["best"].tolist()
        assert back["method"].tolist() == frame["method"].tolist()
    assert (tmp_path / "report" / "report.md").is_file() and (tmp_path / "report" / "tables.tex").is_file()


def test_unknown_format_and_missing_run(tmp_path):
    with pytest.raises(ValueError, match="pdf"):
        parse_formats("latex,pdf")
    with pytest.raises(RunFormatError, match="results.parquet"):
        load_run(tmp_path)


def test_missing_column_is_named(tmp_path, run_dir):
    frame = pd.read_parquet(run_dir / "results.parquet").drop(columns=["RTE"])
    frame.to_parquet(run_dir / "results.parquet", index=False)
    with pytest.raises(RunFormatError, match="RTE"):
        load_run(run_dir)


def test_leaking_protocol_warns_in_every_table(tmp_path):
    rows = [row("identity-prior", "demo", "fire", f, np.nan, 0.0, RRE=0.0, RTE=0.0, prior_rotation_deg=0.0, prior_translation_m=0.0) for f in range(3)]
    reason = "the pose prior has zero noise, so the prior handed to every method IS the ground-truth pose"
    run_dir = write_run(tmp_path / "run", rows, [cell_entry("demo", "chess", ["fire"])], methods=["identity-prior"], summary_extra={"leaking": True, "leak_reasons": [reason]})
    run = load_run(run_dir)
    assert run.leak_warnings and reason in run.leak_warnings[0]
    for table in all_tables(run):
        caption = render_latex(table).split(r"\caption{", 1)[1].split("\n", 1)[0]
        assert caption.startswith(r"\textbf{WARNING, LEAKING PROTOCOL") and "zero noise" in caption
        assert render_markdown(table).split("\n")[2].startswith("> **WARNING, LEAKING PROTOCOL")
    summary = json.loads((run_dir / "summary.json").read_text())
    summary["leaking"] = False
    (run_dir / "summary.json").write_text(json.dumps(summary))
    assert load_run(run_dir).leak_warnings == []


def test_per_dataset_table_labels(tmp_path):
    rows = [row("m", "K", f"scene_{k:02d}", 0, 0.1 * k, 0.01, dataset="rgbdv2") for k in (11, 12)]
    cells = [{"name": "K", "label": "trained on redkitchen", "train": [{"dataset": "7scenes", "scenes": ["redkitchen"]}], "test": [{"dataset": "rgbdv2", "scene": "", "label": ""}]}]
    run = load_run(write_run(tmp_path / "run", rows, cells, methods=["m"]))
    table = per_dataset_table(run, SceneStats(run))
    assert [c.label for c in table.blocks[0].columns] == ["RG-11", "RG-12", "AVG"]
    assert table.blocks[0].corner == "IR (rgbdv2)"
    assert [c.label for c in cross_scene_table(run, SceneStats(run)).blocks[0].columns][0] == "K→RG-11"


def test_recall_curve_matches_rr_at_the_threshold(run_dir):
    run = load_run(run_dir)
    for method, frame in run.results.groupby("method"):
        at = recall_at(frame, np.array([EVAL.rr_threshold]))[0]
        assert at == pytest.approx(frame.groupby("scene")["RR"].mean().mean())
    weak = run.results[run.results["method"] == "weak"]
    assert recall_at(weak, np.array([0.005, 0.5])) == pytest.approx([0.0, 0.75])  # NaN RMSE never counts


def test_figures_are_written(tmp_path, run_dir):
    run = load_run(run_dir)
    import matplotlib.image as mpimg

    for path in (rr_vs_threshold(run, tmp_path), rr_vs_prior_noise(run, tmp_path)):
        image = mpimg.imread(path)
        assert image.shape[0] > 200 and image.std() > 0.01


def _colour_counts(image):
    """(red, green) pixel counts of an RGB(A) float image: the outlier and inlier line colours."""
    image = image[..., :3]
    red = (image[..., 0] > 0.8) & (image[..., 1] < 0.2) & (image[..., 2] < 0.2)
    green = (image[..., 1] > 0.7) & (image[..., 0] < 0.4) & (image[..., 2] < 0.4)
    return int(red.sum()), int(green.sum())


@pytest.fixture()
def pictured_run(tmp_path):
    """A one-sample RUN whose data has segments (slic), answered by `good` (30 of 40 correspondences
    right) and `bad` (all 40 are 50 cm off, no pose: a failure)."""
    from i2pbench.geometry import backproject, invert, transform
    from i2pbench.segment import make_annotator
    from i2pbench.segment.annotate import own_view
    from i2pbench.store import DatasetWriter
    from i2pbench.toy import toy_sample

    sample = toy_sample(3, dataset="7scenes", scene="fire")
    sample = make_annotator("slic")(sample, [own_view(sample)])
    writer = DatasetWriter(tmp_path / "data", "7scenes", "toy", "1", {"segmenter": "slic"})
    with writer.scene("fire") as sw:
        sw.add(sample)
    cam, uv = backproject(sample.depth_m, sample.intrinsics)
    pick = np.random.default_rng(0).choice(len(cam), 40, replace=False)
    points = transform(invert(sample.T_cam_from_cloud), cam[pick].astype(np.float64)).astype(np.float32)
    good = points.copy()
    good[:10] += np.float32(0.5)  # 10 of 40 correspondences are 50 cm off: outliers
    rows = [row("good", "C", "fire", 0, 0.75, 0.01, sample_id=sample.sample_id), row("bad", "C", "fire", 0, 0.0, np.nan, sample_id=sample.sample_id)]
    run_dir = write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire"])], methods=["good", "bad"], data=tmp_path / "data")
    for r, answer in zip(rows, (good, points + np.float32(0.5))):
        job = RunFiles(run_dir).predictions(r["job"])
        job.parent.mkdir(parents=True)
        write_predictions(job, [Prediction(sample.sample_id, uv[pick], answer)])
    return load_run(run_dir), sample


def test_compare_figure_puts_methods_side_by_side_with_their_inliers(tmp_path, pictured_run):
    import matplotlib.image as mpimg

    from i2pbench.reports.pictures import compare_figure, offset_view

    run, sample = pictured_run
    T_view = offset_view(sample)
    gt_centre, view_centre = invert(sample.T_cam_from_cloud)[:3, 3], invert(T_view)[:3, 3]
    assert np.linalg.norm(gt_centre - view_centre) > 0.2  # the cloud panel is seen from elsewhere than the camera
    path = compare_figure(run, "C", sample.sample_id, ["good", "bad"], "a test", tmp_path / "fig")
    assert path.name == f"compare_{sample.sample_id.replace('/', '__')}.png"
    image = mpimg.imread(path)
    half = image.shape[1] // 2
    red_good, green_good = _colour_counts(image[:, :half])
    red_bad, green_bad = _colour_counts(image[:, half:])
    assert green_good > red_good > 50  # 30 green lines against 10 red ones
    assert red_bad > 50 and red_bad > 10 * green_bad  # every line of `bad` is an outlier


def test_compared_samples_pick_best_median_worst_and_a_failure(tmp_path):
    from i2pbench.reports.run_data import compared_methods, compared_samples

    rmse = {"good": [0.01, 0.02, 0.03, 0.04, 0.05], "other": [0.03, 0.01, 0.05, 0.02, np.nan]}
    rows = [row(m, "C", "fire", f, 0.5, r) for m, values in rmse.items() for f, r in enumerate(values)]
    rows += [row("oracle", "C", "fire", f, 1.0, 0.0) for f in range(5)]
    run = load_run(write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire"])], methods=["oracle", "good", "other"]))
    assert compared_methods(run) == ["good", "other", "oracle"]  # the oracle last
    picks = compared_samples(run)
    # median RMSE of good and other per frame: 0.02, 0.015, 0.04, 0.03, inf (other failed on frame 4)
    assert [(sid.rsplit("/", 1)[1], why.split(" ")[0]) for _, sid, why in picks] == [("1", "best"), ("0", "median"), ("2", "worst"), ("4", "a")]
    assert "1 of 2 method rows failed" in picks[-1][2]


def test_segments_figure_shows_2d_3d_and_edges(tmp_path, pictured_run):
    import matplotlib.image as mpimg

    from i2pbench.reports.pictures import segments_figure

    run, sample = pictured_run
    assert run.segmentation() == {"7scenes": [{"segmenter": "slic", "options": {}}]}
    path = segments_figure(run, sample.sample_id, tmp_path / "fig")
    assert path.name == f"segments_{sample.sample_id.replace('/', '__')}.png"
    image = mpimg.imread(path)[..., :3]
    thirds = [image[:, k * image.shape[1] // 3 : (k + 1) * image.shape[1] // 3] for k in range(3)]
    assert all(t.std() > 0.05 for t in thirds)  # three drawn panels


def test_all_figures_of_a_pictured_run(tmp_path, pictured_run):
    from i2pbench.reports.figures import all_figures

    run, sample = pictured_run
    names = sorted(p.name for p in all_figures(run, tmp_path / "fig"))
    stem = sample.sample_id.replace("/", "__")
    assert names == [f"compare_{stem}.png", "rr_vs_prior_noise.png", "rr_vs_rmse_threshold.png", f"segments_{stem}.png"]


def test_shipped_protocol_labels_and_sweep_rows(tmp_path):
    """Cells and labels of the shipped Table 1 protocol (as the runner resolves them); sweep rows stay
    out of the tables."""
    from i2pbench.protocol import load_protocol

    protocol = load_protocol("7scenes-cross-scene").to_dict()
    rows = [row("m1", "C", "fire", 0, 0.5, 0.01, test="C->F"), row("m2", "C", "fire", 0, 0.4, 0.01, test="C->F")]
    rows += [row("m1", "O", "fire", 0, 0.3, 0.01, test="O->F"), row("m2", "O", "fire", 0, 0.2, 0.01, test="O->F")]
    rows.append(row("m1", "C", "fire", 0, 0.99, 0.01, test="C->F", prior_level="sweep", prior_rotation_deg=20.0, prior_translation_m=0.4))
    tests = {c: [{"label": f"{c}->F", "key": "7scenes/fire", "dataset": "7scenes", "scene": "fire"}] for c in ("C", "O")}
    run = load_run(write_run(tmp_path / "run", rows, protocol["cells"], methods=["m1", "m2"], tests=tests))
    table = cross_scene_table(run, SceneStats(run))
    assert [(b.corner, [c.label for c in b.columns]) for b in table.blocks] == [
        ("IR", ["C→F", "AVG"]), ("RR", ["C→F", "AVG"]), ("IR", ["O→F", "AVG"]), ("RR", ["O→F", "AVG"])
    ]
    assert {r.method: r.values[0] for r in table.blocks[0].rows} == pytest.approx({"m1": 0.5, "m2": 0.4})  # not 0.99
    assert "C = trained on chess" in table.caption
    per_dataset = per_dataset_table(run, SceneStats(run))
    assert [c.label for c in per_dataset.blocks[0].columns] == ["F", "AVG"]
    assert [r.method for r in per_dataset.blocks[0].rows] == ["m1 [C]", "m2 [C]", "m1 [O]", "m2 [O]"]


def test_datasets_without_depth_show_pixel_ir(tmp_path):
    rows = [row(m, "K", "09", f, np.nan, 0.01, dataset="kitti", IR_px=v, RTE=rte) for m, v, rte in (("a", 0.3, 0.2), ("b", 0.5, 0.4)) for f in range(2)]
    cells = [{"name": "K", "label": "fine-tuned on KITTI 00-08", "train": [{"dataset": "kitti", "scenes": ["00"]}], "test": [{"dataset": "kitti", "scene": "09"}]}]
    run = load_run(write_run(tmp_path / "run", rows, cells, methods=["a", "b"]))
    stats = SceneStats(run)
    pose = pose_error_tables(run, stats)[0]
    block, values = block_values(pose, "09")
    assert [c.label for c in block.columns] == ["IR_px", "RR", "RTE/m", "RRE/deg"]
    assert values["b"][0] == pytest.approx(0.5) and values["a"][2] == pytest.approx(0.2)
    assert [{block.rows[i].method for i in b} for b in block.best()] == [{"b"}, {"a", "b"}, {"a"}, {"a", "b"}]  # a tie bolds both
    assert "IR_px" in pose.definitions and "IR" not in pose.definitions
    assert cross_scene_table(run, stats).blocks[0].corner == "IR_px"


def test_classify_correspondences_without_depth_uses_pixel_radius(tmp_path):
    from i2pbench.geometry import project, transform
    from i2pbench.reports.pictures import classify_correspondences
    from i2pbench.toy import toy_sample

    sample = toy_sample(5)
    sample.depth = None
    points = sample.points[:20].astype(np.float64)
    uv, _ = project(transform(sample.T_cam_from_cloud, points), sample.intrinsics)
    uv[:5] += 30.0  # 30 px off: beyond the 8 px radius of IR_px
    run_dir = write_run(tmp_path / "run", [row("m", "C", "fire", 0, 0.5, 0.01)], [cell_entry("C", "chess", ["fire"])], methods=["m"])
    scored, inlier, rule = classify_correspondences(load_run(run_dir), sample, uv, points)
    assert scored.all() and inlier.tolist() == [False] * 5 + [True] * 15 and "8 px" in rule


def test_rgbd_and_in_process_rows_are_marked_and_rgbd_is_never_bold_against_image_only(tmp_path):
    rows = [row("depthy", "C", "fire", f, 0.9, 0.001) for f in range(2)] + [row("imageonly", "C", "fire", f, 0.5, 0.01) for f in range(2)]
    rows += [row("debug", "C", "fire", f, 0.4, 0.01, isolated=False) for f in range(2)]
    run_dir = write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire"])], methods=["depthy", "imageonly", "debug"])
    summary = json.loads((run_dir / "summary.json").read_text())
    summary["methods"]["depthy"]["inputs"] = ["depth"]
    (run_dir / "summary.json").write_text(json.dumps(summary))
    run = load_run(run_dir)
    assert run.rgbd_methods == {"depthy"} and run.in_process_methods == {"debug"}
    table = cross_scene_table(run, SceneStats(run))
    block = table.blocks[0]
    best = {block.rows[i].method for i in block.best()[0]}
    assert best == {"imageonly"}  # depthy's 0.9 is higher, but it reads depth
    markdown = render_markdown(table)
    assert "depthy (RGB-D)" in markdown and "debug‡" in markdown and "**0.500**" in markdown and "**0.900**" not in markdown
    assert "ran in the runner's process" in markdown and "reads the image's depth" in markdown


def test_the_first_call_is_timed_apart(tmp_path):
    rows = [row("m", "C", "fire", 0, 0.5, 0.01, runtime=2.0, time_warmup_s=1.9), row("m", "C", "fire", 1, 0.5, 0.01, runtime=0.1), row("m", "C", "fire", 2, 0.5, 0.01, runtime=0.3)]
    run = load_run(write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire"])], methods=["m"]))
    block = runtime_table(run).blocks[0]
    labels = [c.label for c in block.columns]
    values = dict(zip(labels, block.rows[0].values))
    assert values["All"] == pytest.approx(200.0) and values["first call"] == pytest.approx(1900.0)  # (100 + 300) / 2, not (2000 + 100 + 300) / 3
    assert run.summary["methods"]["m"]["cells"]["C"]["runtime"]["runtime_s"] == pytest.approx(0.2)
