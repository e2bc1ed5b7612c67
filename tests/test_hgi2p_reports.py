"""The hgi2p rows of the protocols and the report layouts made for them: the ablation-office variants
(which share a trained model), the ablation tables (one row per variant, switch and setting columns,
Precision), the sweep tables (values as columns) and the runtime table in the paper's layout, on hand-
built RUNs whose method rows carry the resolved configs of the protocol's variants."""

from __future__ import annotations

import dataclasses
import json
import math
from collections import defaultdict

import numpy as np
import pandas as pd
import pytest
from report_fixtures import row

from i2pbench.config import to_mapping
from i2pbench.methods.hgi2p.ablation import PAPER_SETUP
from i2pbench.protocol import load_protocol
from i2pbench.reports.latex import render_latex
from i2pbench.reports.markdown import render_markdown
from i2pbench.reports.run_data import load_run
from i2pbench.reports.contents import all_tables
from i2pbench.runplan import resolve_methods
from i2pbench.summary import run_summary

ABLATION = load_protocol("ablation-office")
SHARED = {"hgi2p", "hgi2p-noprune", "hgi2p-crit1", "hgi2p-d5", "hgi2p-d10", "hgi2p-d20", "hgi2p-d25", "hgi2p-tau-fixed"}


def _labels() -> list[str]:
    return ["matr", "hgi2p", *ABLATION.variants]


def test_ablation_variants_share_one_model_where_only_inference_differs():
    specs = resolve_methods(_labels(), ABLATION, {})
    groups = defaultdict(set)
    for spec in specs:
        groups[json.dumps(spec.training_key(), sort_keys=True)].add(spec.label)
    assert SHARED in groups.values()
    assert sorted(len(g) for g in groups.values()) == [1] * (len(specs) - len(SHARED)) + [len(SHARED)]
    configs = {s.label: s.config for s in specs}
    assert all(configs[label]["prior_noise_deg"] == 10.0 and configs[label]["prior_noise_m"] == 0.2 for label in configs if label != "matr")
    for name in ("7scenes-cross-scene", "demo"):
        protocol = load_protocol(name)
        full, noprune = resolve_methods(["hgi2p", "hgi2p-noprune"], protocol, {})
        assert full.training_key() == noprune.training_key() and noprune.config["pruning"] is False
        assert full.config["prior_noise_deg"] == protocol.prior.rotation_deg and full.config["prior_noise_m"] == protocol.prior.translation_m


def test_table_11_sweeps_delta_rej_with_criterion_one_alone():
    """Table 11's rows as the paper ran them: criterion I alone (its 15 px value is Table 9's criterion-I
    RR), pruning on, one trained model with hgi2p; only delta_rej differs from hgi2p-crit1."""
    configs = {s.label: s.config for s in resolve_methods(_labels(), ABLATION, {})}
    sweep = {label: configs[label] for label in ("hgi2p-crit1", "hgi2p-d5", "hgi2p-d10", "hgi2p-d20", "hgi2p-d25")}
    assert [c["delta_rej"] for c in sweep.values()] == [15.0, 5.0, 10.0, 20.0, 25.0]
    for label, config in sweep.items():
        setup = {key: value(config) for key, (_, value) in PAPER_SETUP.items()}
        assert (setup["criterion_I"], setup["criterion_II"]) == (True, False), label
        assert {k for k in config if config[k] != configs["hgi2p-crit1"][k]} <= {"delta_rej"}, label
    assert configs["hgi2p"]["criterion_2"] is True  # the full model keeps both criteria (Table 9's last row)


def test_every_printed_ablation_setup_has_a_variant():
    """Each printed row of Tables 7-9 and 11-13 is realised by a row of the protocol (its config read
    through PAPER_SETUP); a row the printed one `matches` realises it."""
    specs = {s.label: s.config for s in resolve_methods(_labels(), ABLATION, {}) if s.name == "hgi2p"}
    setups = {label: {k: value(c) for k, (_, value) in PAPER_SETUP.items()} for label, c in specs.items()}
    for printed in ABLATION.published:
        wanted = {**printed.switches, **printed.settings}
        if not wanted or "prompt" in wanted:
            continue
        hits = [label for label, s in setups.items() if all(s[k] == v for k, v in wanted.items())]
        assert printed.matches in hits if printed.matches else hits, printed.describe()


def _write(tmp_path, labels, irs, stages=None, protocol=ABLATION, device=None, precision=None):
    """A RUN of `protocol`'s cell O on two test scenes, two samples each, one method row per label with
    IR `irs[label]` (all registered), optional per-stage seconds and per-sample edge precisions
    (`precision[label]`: one value per sample, NaN elsewhere); the method rows carry their resolved
    configs as the runner records them."""
    specs = resolve_methods(labels, protocol, {})
    rows = []
    for spec in specs:
        for scene, label in (("chess", "O->C"), ("fire", "O->F")):
            for f in range(2):
                extra = {f"time_{s}_s": v for s, v in (stages or {}).get(spec.label, {}).items()}
                if spec.label in (precision or {}):
                    extra["edge_precision"] = precision[spec.label][2 * (scene == "fire") + f]
                rows.append(row(spec.label, "O", scene, f, irs[spec.label], 0.01, test=label, **extra))
    frame = pd.DataFrame(rows)
    path = tmp_path / "run"
    path.mkdir()
    frame.to_parquet(path / "results.parquet", index=False)
    cells = protocol.to_dict()["cells"]
    tests = {"O": [{"label": t, "key": f"7scenes/{s}", "dataset": "7scenes", "scene": s} for s, t in (("chess", "O->C"), ("fire", "O->F"))]}
    evaluation = dataclasses.replace(protocol.evaluation, bootstrap_samples=0)
    run = {
        "run_format_version": 2, "missing_tests": [], "tests": tests,
        "protocol": {"name": protocol.name, "cells": cells, "prior": to_mapping(protocol.prior)},
        "methods": {s.label: s.describe() for s in specs}, "published": [to_mapping(r) for r in protocol.published],
    }  # fmt: skip
    (path / "summary.json").write_text(json.dumps(run_summary(run, frame, evaluation, {})))
    config = {"data": "", "versions": {}, "evaluation": evaluation.to_dict(), "run": run, "device": device or {"device": "cpu", "name": "test CPU"}}
    (path / "config.json").write_text(json.dumps(config))
    return {t.name: t for t in all_tables(load_run(path))}


@pytest.fixture()
def ablation_run(tmp_path):
    labels = _labels()
    irs = {label: round(0.30 + 0.01 * k, 2) for k, label in enumerate(labels)}
    return _write(tmp_path, labels, irs, precision={"hgi2p-e1": [0.9, 0.7, np.nan, 0.5]}), irs


def test_switch_tables_show_one_row_per_variant_with_its_marks(ablation_run):
    tables, irs = ablation_run
    [block] = tables["paper_tab_ab_1"].blocks
    assert block.text_columns == ["E1", "E2", "E3"] and [c.label for c in block.columns] == ["Precision", "IR", "RR"]
    measured = [r for r in block.rows if not r.reported]
    assert [(r.method, r.texts) for r in measured] == [("hgi2p-noprune", ["✓", "✓", "✓"]), ("hgi2p-e1", ["✓", "", ""]), ("hgi2p-e12", ["✓", "✓", ""])]
    assert [r.values[1] for r in measured] == pytest.approx([irs["hgi2p-noprune"], irs["hgi2p-e1"], irs["hgi2p-e12"]])
    precision = {r.method: r.values[0] for r in measured}
    assert precision["hgi2p-e1"] == pytest.approx((0.8 + 0.5) / 2)  # scene means (a NaN sample left out), then their mean
    assert math.isnan(precision["hgi2p-noprune"]) and math.isnan(precision["hgi2p-e12"])  # rows without predicted edges: N/A
    deltas = {r.method: r.deltas for r in measured}
    assert deltas["hgi2p-e1"] == pytest.approx([0.65 - 0.826, irs["hgi2p-e1"] - 0.478, 1.0 - 0.610])  # against the printed E1-only row
    table = tables["paper_tab_ab_1"]
    assert "Precision (edge precision): per sample, the share of the predicted I2P edges" in table.caption
    assert "N/A" in render_markdown(table) and r"$\checkmark$" in render_latex(table)

    [block] = tables["paper_tab_ab_3"].blocks
    assert [(r.method, r.texts) for r in block.rows if not r.reported] == [("hgi2p", ["✓", "✓"]), ("hgi2p-noprune", ["", ""]), ("hgi2p-crit1", ["✓", ""])]
    [block] = tables["paper_tab_supp_ab_2"].blocks
    assert [(r.method, r.texts) for r in block.rows] == [
        ("hgi2p", ["Adaptive (Top-K selection)"]), ("hgi2p-tau-fixed", ["Fixed"]), ("Hg-I2P", ["Fixed"]), ("Hg-I2P", ["Adaptive (Top-K selection)"]),
    ]  # fmt: skip
    fixed = next(r for r in block.rows if r.method == "hgi2p-tau-fixed")
    assert fixed.deltas == pytest.approx([irs["hgi2p-tau-fixed"] - 0.537, 1.0 - 0.685])


def test_sweep_tables_take_each_column_from_its_variant(ablation_run):
    tables, irs = ablation_run
    beta = tables["paper_tab_ab_2"]
    ir_block = next(b for b in beta.blocks if b.corner.startswith("IR"))
    assert [c.label for c in ir_block.columns] == ["0", "0.05", "0.1", "0.15", "0.2", "0.25"]
    measured, printed = ir_block.rows
    assert measured.values == pytest.approx([irs[k] for k in ("hgi2p-beta0", "hgi2p-beta005", "hgi2p-noprune", "hgi2p-beta015", "hgi2p-beta020", "hgi2p-beta025")])
    assert printed.reported and printed.values == pytest.approx([0.462, 0.478, 0.494, 0.482, 0.454, 0.437])
    delta = tables["paper_tab_supp_ab_1"]
    [rr_block] = delta.blocks  # RR only
    assert [c.label for c in rr_block.columns] == ["5", "10", "15", "20", "25"] and rr_block.rows[0].values == pytest.approx([1.0] * 5)
    assert "15: hgi2p-crit1;" in delta.caption and "5: hgi2p-d5" in delta.caption  # delta_rej with criterion I alone
    assert rr_block.rows[0].values[2] == pytest.approx(1.0) and "hgi2p;" not in delta.caption
    lam = tables["paper_tab_supp_ab_3"]
    assert "0.064: hgi2p-noprune" in lam.caption and "0.032: hgi2p-l032" in lam.caption


def test_a_sweep_value_without_its_variant_is_na(tmp_path):
    tables = _write(tmp_path, ["hgi2p", "hgi2p-noprune", "hgi2p-beta0"], {"hgi2p": 0.5, "hgi2p-noprune": 0.4, "hgi2p-beta0": 0.3})
    ir_block = next(b for b in tables["paper_tab_ab_2"].blocks if b.corner.startswith("IR"))
    values = ir_block.rows[0].values
    assert values[0] == pytest.approx(0.3) and values[2] == pytest.approx(0.4) and all(math.isnan(values[k]) for k in (1, 3, 4, 5))
    assert "0.05: not run" in tables["paper_tab_ab_2"].caption


def test_runtime_table_in_the_papers_layout(tmp_path):
    stages = {
        "matr": {"preprocess": 0.010, "backbones": 0.050, "coarse_matching": 0.007, "fine_matching": 0.013},
        "hgi2p": {"segmentation": 0.200, "preprocess": 0.020, "backbones": 0.050, "coarse_matching": 0.007, "mp_mining": 0.004, "he_adapting": 0.030, "fine_matching": 0.013, "hc_pruning": 0.006},
    }  # fmt: skip
    tables = _write(tmp_path, ["matr", "hgi2p"], {"matr": 0.3, "hgi2p": 0.4}, stages, device={"device": "cpu", "name": "Test CPU 9000"})
    table = tables["paper_tab_ab_4"]
    [block] = table.blocks
    assert [c.label for c in block.columns] == ["Segmentation", "Initialisation", "MP-mining", "HE-adapting", "HC-pruning", "All", "FPS"]
    values = {r.method: r.values for r in block.rows}
    assert values["hgi2p"] == pytest.approx([200.0, 90.0, 4.0, 30.0, 6.0, 330.0, 1000 / 330])
    assert np.isnan(values["matr"][0]) and values["matr"][1] == pytest.approx(80.0) and values["matr"][5:] == pytest.approx([80.0, 12.5])
    assert values["Hg-I2P"] == pytest.approx([47.2, 72.4, 3.9, 34.6, 19.7, 177.8, 5.6]) and np.isnan(values["MATR"][:6]).all() and values["MATR"][6] == 12.8
    texts = {r.method: r.texts for r in block.rows}
    assert texts["hgi2p"] == ["cpu (Test CPU 9000)"] and texts["Hg-I2P"] == ["NVIDIA GTX 3080"] and texts["MATR"] == ["not stated"]
    assert "on cpu (Test CPU 9000)" in table.caption and block.delta_columns == []
