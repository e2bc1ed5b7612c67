"""The paper's layouts on small hand-built RUNs of the shipped protocols: the paper's printed rows beside
the measured ones (italic, marked, never bold, with deltas), the compact tables (Tables 3, 5, 6, 10,
an ablation), the TUM block, and what every caption says (prior, segmentation, metric variant)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from report_fixtures import block_values, cell_entry, row, write_run

from i2pbench.protocol import load_protocol
from i2pbench.reports.captions import segmentation_text
from i2pbench.reports.latex import render_latex
from i2pbench.reports.markdown import render_markdown
from i2pbench.reports.run_data import load_run
from i2pbench.reports.contents import all_tables


def _tables(run_dir):
    return {t.name: t for t in all_tables(load_run(run_dir))}


def _cells(markdown: str, first: str) -> list[str]:
    """The cells of the first Markdown table line whose first cell is `first`."""
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in markdown.splitlines() if line.startswith("|")]
    return next(r for r in rows if r[0] == first)


def _run_of(protocol_name, tmp_path, rows, tests, methods=("matr", "hgi2p"), **evaluation):
    """A RUN of a shipped protocol (its cells, published rows and evaluation, with `evaluation` changes)."""
    protocol = load_protocol(protocol_name)
    config = dataclasses.replace(protocol.evaluation, bootstrap_samples=0, **evaluation)
    return write_run(tmp_path / protocol_name, rows, protocol.to_dict()["cells"], methods=list(methods), tests=tests, published=protocol.published, evaluation=config)


@pytest.fixture()
def cross_dataset(tmp_path):
    """cross-dataset protocol, cell K, one scene of ScanNet (SC-1, RR at 5 cm) and of TUM (fr1, 10 cm).

    matr: ScanNet IR 0.4 / 0.5 (0.45), RMSE 0.01 / 0.2 (RR 0.5); TUM IR 0.3, RR 1, RTE 0.04, RRE 1.5.
    hgi2p: ScanNet IR 0.6 / 0.6, RR 1 (higher than the paper's Hg-I2P IR 0.586 would not matter: the
    printed 0.626 of SC-1 is higher still and must not be bold).
    """
    rows = [row("matr", "K", "scene0707_00", f, ir, rmse, dataset="scannet", threshold=0.05, test="SC-1") for f, (ir, rmse) in enumerate([(0.4, 0.01), (0.5, 0.2)])]
    rows += [row("hgi2p", "K", "scene0707_00", f, 0.6, 0.01, dataset="scannet", threshold=0.05, test="SC-1") for f in range(2)]
    rows += [row(m, "K", "freiburg1_desk", f, ir, 0.02, RTE=0.04, RRE=1.5, dataset="tum", threshold=0.10, test="fr1") for m, ir in (("matr", 0.3), ("hgi2p", 0.4)) for f in range(2)]
    tests = {"K": [{"label": "SC-1", "key": "scannet/scene0707_00", "dataset": "scannet", "scene": "scene0707_00"}, {"label": "fr1", "key": "tum/freiburg1_desk", "dataset": "tum", "scene": "freiburg1_desk"}]}
    return _run_of("cross-dataset", tmp_path, rows, tests)


def test_table2_blocks_carry_the_printed_rows_never_bold_with_a_delta(cross_dataset):
    table = _tables(cross_dataset)["per_dataset"]
    assert "Table 2 (tab:res_2)" in table.title
    block, values = block_values(table, "IR (scannet)")
    assert [c.label for c in block.columns] == ["SC-1", "AVG"]
    assert [r.method for r in block.rows] == ["matr", "hgi2p", "MATR", "Top-I2P", "MinCD", "Hg-I2P"]
    assert [r.reported for r in block.rows] == [False, False, True, True, True, True]
    assert values["MATR"] == pytest.approx([0.495, 0.451]) and values["Hg-I2P"] == pytest.approx([0.626, 0.586])
    assert [{block.rows[i].method for i in b} for b in block.best()] == [{"hgi2p"}, {"hgi2p"}]  # not Hg-I2P's 0.626
    assert block.header()[-1] == "Δ AVG"
    deltas = {r.method: r.deltas for r in block.rows}
    assert deltas["matr"] == pytest.approx([0.45 - 0.451]) and deltas["hgi2p"] == pytest.approx([0.6 - 0.586])
    assert np.isnan(deltas["MATR"][0])  # a reported row has no delta
    _, rr = block_values(table, "RR (scannet)")
    rr_block = next(b for b in table.blocks if b.corner == "RR (scannet)")
    assert {r.method: r.deltas[0] for r in rr_block.rows if not r.reported} == pytest.approx({"matr": 0.5 - 0.842, "hgi2p": 1.0 - 0.922})  # both at 5 cm

    md = render_markdown(table)
    reported_lines = [line for line in md.splitlines() if "(reported)" in line and line.startswith("|")]
    assert reported_lines and all("**" not in line for line in reported_lines)
    assert _cells(md, "*MATR (reported)*") == ["*MATR (reported)*", "*0.495*", "*0.451*", ""]
    assert _cells(md, "hgi2p") == ["hgi2p", "**0.600**", "**0.600**", "+0.014"]
    tex = render_latex(table)
    matr = next(line for line in tex.splitlines() if line.startswith(r"\textit{MATR (reported)}"))
    assert r"\textit{0.451}" in matr and r"\textbf" not in matr
    assert r"\cmidrule(lr){1-4}" in tex and r"$\Delta$ AVG" in tex
    assert "Italic rows marked (reported)" in md and "Δ: the measured value minus the reported one" in md


def test_table3_compact_venue_ir_rr_with_per_row_thresholds(cross_dataset):
    table = _tables(cross_dataset)["paper_tab_res_3"]
    assert table.title.startswith("Table 3 (tab:res_3)")
    [block] = table.blocks
    assert block.corner == "scannet" and [c.label for c in block.columns] == ["IR", "RR"]
    assert block.text_columns == ["Venue", "RR at"]
    by_name = {r.method: r for r in block.rows}
    assert by_name["Glue†"].texts == ["CVPR 2020", "30 cm"] and by_name["MATR"].texts == ["ICCV 2023", "5 cm"] and by_name["matr"].texts == ["", "5 cm"]
    assert by_name["LCD†"].texts == ["AAAI 2020", ""]  # it prints no RR
    assert np.isnan(by_name["LCD†"].values[1])  # printed N/A
    assert by_name["matr"].values == pytest.approx([0.45, 0.5]) and by_name["matr"].deltas == pytest.approx([0.45 - 0.451, 0.5 - 0.842])
    assert by_name["hgi2p"].deltas == pytest.approx([0.6 - 0.586, 1.0 - 0.922])
    assert [r.method for r in block.rows if r.reported] == ["LCD†", "Glue†", "P2-Net", "MATR", "FreeReg†", "Top-I2P", "MinCD", "Hg-I2P"]
    md = render_markdown(table)
    assert _cells(md, "scannet") == ["scannet", "Venue", "RR at", "IR", "RR", "Δ IR", "Δ RR"]
    assert _cells(md, "*Glue† (reported)*") == ["*Glue† (reported)*", "*CVPR 2020*", "*30 cm*", "*0.183*", "*0.065*", "", ""]
    assert _cells(md, "hgi2p") == ["hgi2p", "", "5 cm", "**0.600**", "**1.000**", "+0.014", "+0.078"]
    assert "LCD† (reported): dagger: evaluated with an RR threshold of 30 cm" in md


def test_tum_block_titled_as_the_paper_with_all_four_metrics(cross_dataset):
    tables = _tables(cross_dataset)
    tum = tables["pose_errors_tum"]
    assert "Table 4 (tab:res_6)" in tum.title and "Table 4" not in tables["pose_errors_scannet"].title
    block, values = block_values(tum, "fr1")
    assert [c.label for c in block.columns] == ["IR", "RR", "RTE/m", "RRE/deg"]
    assert values["MATR"] == pytest.approx([0.319, 0.595, 0.037, 1.238]) and values["Hg-I2P"] == pytest.approx([0.380, 0.681, 0.035, 1.147])
    matr = next(r for r in block.rows if r.method == "matr")
    assert matr.deltas == pytest.approx([0.3 - 0.319, 1.0 - 0.595, 0.04 - 0.037, 1.5 - 1.238])
    assert [b.corner for b in tum.blocks] == ["fr1"]  # one scene: no AVG block
    best = block.best()
    assert all(not block.rows[i].reported for b in best for i in b)
    md = render_markdown(tum)
    assert "| fr1 " in md and "| Δ RTE/m " in md


def test_table10_pools_every_cell_per_method(tmp_path):
    """7scenes-cross-scene, cells C and O: the supplement's mean RTE/RRE is the mean over all (cell, test
    scene) columns of each column's mean over its registered pairs."""
    rows = [row("matr", "C", "fire", f, 0.5, 0.01, RTE=rte, RRE=1.0, test="C->F") for f, rte in enumerate([0.02, 0.04])]  # column mean 0.03
    rows += [row("matr", "O", "fire", 0, 0.5, 0.01, RTE=0.01, RRE=2.0, test="O->F"), row("matr", "O", "chess", 0, 0.5, 0.01, RTE=0.05, RRE=3.0, test="O->C")]
    rows += [row("matr", "O", "chess", 1, 0.5, 0.2, RTE=0.5, RRE=9.0, test="O->C")]  # not registered: left out of RTE/RRE
    tests = {"C": [{"label": "C->F", "key": "7scenes/fire", "dataset": "7scenes", "scene": "fire"}], "O": [{"label": "O->F", "key": "7scenes/fire", "dataset": "7scenes", "scene": "fire"}, {"label": "O->C", "key": "7scenes/chess", "dataset": "7scenes", "scene": "chess"}]}
    run_dir = _run_of("7scenes-cross-scene", tmp_path, rows, tests, methods=["matr"])
    tables = _tables(run_dir)
    assert "pooled" not in tables  # the paper's pooled table replaces the generic one
    table = tables["paper_tab_supp_exp_1"]
    [block] = table.blocks
    assert block.corner == "every cell pooled" and [c.label for c in block.columns] == ["RTE/m", "RRE/deg"]
    _, values = block_values(table, "every cell pooled")
    assert values["matr"] == pytest.approx([(0.03 + 0.01 + 0.05) / 3, (1.0 + 2.0 + 3.0) / 3])
    assert values["MATR"] == pytest.approx([0.029, 0.955]) and "Hg-I2P†" in values
    assert next(r for r in block.rows if r.method == "matr").deltas == pytest.approx([0.03 - 0.029, 2.0 - 0.955])
    assert block.text_columns == ["Venue"]
    cross = tables["cross_scene"]
    assert "Table 1 (tab:res_1)" in cross.title
    _, ir = block_values(cross, "IR")  # the first IR block: cell C, columns C->F and AVG
    assert ir["MATR"] == pytest.approx([0.455, 0.387]) and ir["Hg-I2P†"] == pytest.approx([0.547, 0.472])


def test_kitti_compact_rte_rre_only_under_its_metric_variant(tmp_path):
    """kitti-finetune scores CorrI2P's variant: Euler-sum RRE, RR at RTE < 2 m and RRE < 5 deg, pair means."""
    rows = [row("hgi2p", "kitti", "09", f, np.nan, 0.3, dataset="kitti", RTE=rte, RRE=0.5, RRE_euler=eul, RR=rr, IR_px=0.4, threshold=2.0)
            for f, (rte, eul, rr) in enumerate([(0.1, 1.0, 1.0), (0.3, 3.0, 1.0)])]
    rows += [row("hgi2p", "kitti", "10", f, np.nan, 0.3, dataset="kitti", RTE=rte, RRE=0.5, RRE_euler=eul, RR=rr, IR_px=0.4, threshold=2.0)
             for f, (rte, eul, rr) in enumerate([(0.2, 4.0, 1.0), (0.4, 8.0, 0.0)])]  # RRE 8 >= 5: not registered
    run_dir = _run_of("kitti-finetune", tmp_path, rows, None, methods=["hgi2p"])
    table = _tables(run_dir)["paper_tab_res_5"]
    [block] = table.blocks
    assert [c.label for c in block.columns] == ["RTE/m", "RRE/deg"] and block.text_columns == ["Venue"]
    _, values = block_values(table, "cell kitti")
    assert values["hgi2p"] == pytest.approx([(0.1 + 0.3 + 0.2) / 3, (1.0 + 3.0 + 4.0) / 3])  # pairs, not (2.0 + 4.0) / 2
    assert values["Hg-I2P†"] == pytest.approx([0.160, 0.485])
    hg = next(r for r in block.rows if r.method == "hgi2p")
    assert hg.deltas == pytest.approx([0.2 - 0.160, 8 / 3 - 0.485])  # the suite's row matches Hg-I2P†
    for text in (render_markdown(table), render_latex(table)):
        assert "rre\\_definition = euler\\_sum" in text or "rre_definition = euler_sum" in text
        assert "RTE &lt; 2.0 m and RRE &lt; 5.0 deg" in text or "RTE $<$ 2.0 m and RRE $<$ 5.0 deg" in text


def test_rgbdv2_table6_and_an_ablation_render_generically(tmp_path):
    rows = [row(m, "rgbdv2", "scene_11", f, 0.3, 0.05, dataset="rgbdv2", threshold=0.10) for m in ("matr", "hgi2p") for f in range(2)]
    table = _tables(_run_of("rgbdv2-standard", tmp_path, rows, None))["paper_tab_res_4"]
    [block] = table.blocks
    assert [c.label for c in block.columns] == ["IR", "RR"]
    diffreg = next(r for r in block.rows if r.method == "DiffReg†")
    assert diffreg.reported and diffreg.texts == ["ECCV 2024"] and diffreg.values == pytest.approx([0.378, 0.874])
    assert {block.rows[i].method for i in block.best()[1]} == {"matr", "hgi2p"}  # 1.0 each; DiffReg†'s 0.874 never counts

    rows = [row(m, "O", "chess", f, 0.5, 0.01, test="O->C") for m in ("hgi2p", "hgi2p-noprune") for f in range(2)]
    tables = _tables(_run_of("ablation-office", tmp_path, rows, None, methods=("hgi2p", "hgi2p-noprune")))
    ablation = tables["paper_tab_ab_3"]
    [block] = ablation.blocks
    assert block.text_columns == ["criterion_I", "criterion_II"]
    reported = [r for r in block.rows if r.reported]
    assert [(r.texts, r.values) for r in reported] == [(["", ""], pytest.approx([0.494, 0.661])), (["✓", ""], pytest.approx([0.523, 0.682])), (["✓", "✓"], pytest.approx([0.558, 0.690]))]
    deltas = {r.method: r.deltas for r in block.rows if not r.reported}
    assert deltas["hgi2p"] == pytest.approx([0.5 - 0.558, 1.0 - 0.690]) and deltas["hgi2p-noprune"] == pytest.approx([0.5 - 0.494, 1.0 - 0.661])
    assert r"$\checkmark$ & $\checkmark$" in render_latex(ablation).replace(r"\textit{$\checkmark$}", r"$\checkmark$")
    runtime = tables["paper_tab_ab_4"]  # the runtime table in the paper's layout (reports/runtime.py, tested in test_hgi2p_reports.py)
    assert [r.method for r in runtime.blocks[0].rows] == ["Hg-I2P", "MATR"]  # the printed rows only: these rows time no stage


def test_a_users_own_published_row_is_shown_with_its_delta(tmp_path):
    rows = [row("mine", "C", "fire", f, 0.6, 0.01) for f in range(2)]
    published = [{"method": "Theirs", "table": "Table A (tab:mine)", "metric": "IR", "cell": "C", "values": {"fire": 0.9, "AVG": 0.9}, "matches": "mine"}]
    run = load_run(write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire"])], methods=["mine"], published=published))
    table = next(t for t in all_tables(run) if t.name == "cross_scene")
    block, values = block_values(table, "IR")
    assert values["Theirs"] == pytest.approx([0.9, 0.9]) and block.rows[0].deltas == pytest.approx([0.6 - 0.9])
    assert "Table A (tab:mine)" in table.title


def test_captions_name_the_prior_segmentation_and_variant(tmp_path):
    from i2pbench.store import read_manifest

    rows = [row("m", "C", "fire", 0, 0.6, 0.01)]
    data = tmp_path / "data" / "7scenes"
    data.mkdir(parents=True)
    (data / "manifest.json").write_text(json.dumps({"parameters": {"segmenter": "slic"}, "scenes": {"fire": {}}}))
    run = load_run(write_run(tmp_path / "run", rows, [cell_entry("C", "chess", ["fire"])], methods=["m"], data=tmp_path / "data"))
    text = segmentation_text(run)
    assert "this data used slic, not a SAM model" in text and "n_segments=48" in text and "3D fusion (max_frames=12" in text
    manifest = read_manifest(data)
    manifest["scenes"]["fire"]["segmentation"] = {"segmenter": "sam", "options": {"segmenter": {"points_per_side": 8}, "fusion": {"max_frames": 5}}}
    (data / "manifest.json").write_text(json.dumps(manifest))
    text = segmentation_text(load_run(tmp_path / "run"))
    assert "this data used a SAM model" in text and "points_per_side=8" in text and "max_frames=5" in text
    for table in all_tables(load_run(tmp_path / "run")):  # the settings every table shares, stated once by report.md
        assert table.settings["Pose prior"].startswith("the GT pose perturbed by exactly 5° about a random axis and 10 cm")
        assert "(the paper segments images with FastSAM" in table.settings["Segmentation"]
        assert table.settings["Metrics"].startswith("2D3D-MATR definitions")


@pytest.mark.parametrize("name", ["7scenes-cross-scene", "cross-dataset", "kitti-finetune", "rgbdv2-standard", "ablation-office"])
def test_every_shipped_protocol_renders_its_printed_rows_apart(name, tmp_path):
    """Two test scenes per cell of each shipped protocol, three method rows: every table renders balanced
    LaTeX, no reported row is ever bold (LaTeX, Markdown, CSV) and every reported row is italic."""
    import re

    protocol = load_protocol(name)
    rows, tests = [], {}
    for cell in protocol.cells:
        tests[cell.name] = []
        for k, test in enumerate(cell.test[:2]):
            scene = test.scene or f"scene_{k + 1:02d}"
            label = test.label_of(scene, k + 1)
            tests[cell.name].append({"label": label, "key": f"{test.dataset}/{scene}", "dataset": test.dataset, "scene": scene})
            threshold = protocol.evaluation.rr_threshold_for(test.dataset)
            for m, ir in (("matr", 0.99), ("hgi2p", 0.98), ("hgi2p-noprune", 0.97)):  # higher than anything printed
                rows += [row(m, cell.name, scene, f, ir, 0.001, dataset=test.dataset, threshold=threshold, test=label, RTE=0.001, RRE=0.01, RRE_euler=0.02) for f in range(2)]
    run_dir = _run_of(name, tmp_path, rows, tests, methods=("matr", "hgi2p", "hgi2p-noprune"))
    tables = all_tables(load_run(run_dir))
    reported = 0
    for table in tables:
        frame = table.to_frame()
        if len(frame):
            assert not frame.loc[frame["reported"], "best"].any()
            reported += int(frame["reported"].sum())
        tex = render_latex(table)
        depth = 0
        for token in re.findall(r"\\[{}]|[{}]", tex):
            depth += {"{": 1, "}": -1}.get(token, 0)
            assert depth >= 0
        assert depth == 0
        for line in tex.splitlines():
            if "(reported)" in line and "&" in line:
                assert r"\textbf" not in line and line.startswith(r"\textit{")
        for line in render_markdown(table).splitlines():
            if "(reported)" in line and line.startswith("|"):
                assert "**" not in line and line.split("|")[1].strip().startswith("*")
    assert reported > 0  # the protocol's printed rows did show somewhere


def test_pooled_table_shows_edge_precision_when_a_row_predicts_edges(tmp_path):
    """The demo's pooled table: edge precision beside IR / RR for the rows that predict edges (the mean of
    the scene means), N/A for the others; no such column in a run without predicted edges."""
    rows = [row("hgi2p", "synth", scene, f, 0.4, 0.01, edge_precision=p) for scene, ps in (("room01", [0.9, 0.7]), ("room02", [1.0])) for f, p in enumerate(ps)]
    rows += [row("matr", "synth", scene, 0, 0.3, 0.01) for scene in ("room01", "room02")]
    table = _tables(_run_of("demo", tmp_path / "edges", rows, None))["pooled"]
    [block] = table.blocks
    assert [c.label for c in block.columns] == ["IR", "RR", "RTE/m", "RRE/deg", "edge precision"]
    _, values = block_values(table, block.corner)
    assert values["hgi2p"][-1] == pytest.approx((0.8 + 1.0) / 2) and math.isnan(values["matr"][-1])
    plain = _tables(_run_of("demo", tmp_path / "plain", [r for r in rows if r["method"] == "matr"], None, methods=["matr"]))["pooled"]
    assert [c.label for c in plain.blocks[0].columns] == ["IR", "RR", "RTE/m", "RRE/deg"]
