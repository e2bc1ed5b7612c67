"""Hand-built RUN directories for the report tests: results rows with known values, config.json and the
summary.json the runner's summary module builds from them."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from i2pbench.config import to_mapping
from i2pbench.evaluate import RESULT_COLUMNS, EvalConfig
from i2pbench.published import PublishedRow
from i2pbench.summary import run_summary

EVAL = EvalConfig(rr_threshold=0.025, bootstrap_samples=0)


def row(method, cell, scene, frame, IR, RMSE, RRE=1.0, RTE=0.01, runtime=0.1, dataset="7scenes", threshold=EVAL.rr_threshold, **extra):
    """One results row as the runner writes it; RR follows from RMSE and the threshold (unless given)."""
    ok = np.isfinite(RMSE)
    values = {c: np.nan for c in RESULT_COLUMNS}
    values.update(
        sample_id=f"{dataset}/{scene}/seq-01/{frame}", dataset=dataset, scene=scene, split="test", IR=IR, IR_px=IR,
        FMR=float(IR >= 0.1), FMR_px=float(IR >= 0.1), RR=float(ok and RMSE < threshold), RMSE=RMSE,
        RRE=RRE if ok else np.nan, RTE=RTE if ok else np.nan, n_corr=100, IR_no_depth_share=0.0, n_pnp_inliers=50,
        pose_source="estimated", status="ok" if ok else "failed_pose", message="", rr_threshold=threshold,
        runtime_s=runtime, method=method, cell=cell, test=scene, prior_rotation_deg=5.0, prior_translation_m=0.1,
        prior_level="main", privileged=method == "oracle", isolated=method != "oracle", inputs="", job=f"{method}-{cell}-{scene}",
    )
    values.update(extra)
    return values


def cell_entry(name, train, tests, label=""):
    return {
        "name": name, "label": label,
        "train": [{"dataset": "7scenes", "scenes": [train], "splits": ["train"]}],
        "test": [{"dataset": "7scenes", "scene": t, "label": "", "splits": ["test"]} for t in tests],
    }


def write_run(path, rows, cells, methods=("matr_like", "weak", "oracle"), summary_extra=None, data=None, tests=None, published=(), evaluation=EVAL):
    """RUN/results.parquet, config.json (with the protocol's `published` rows, mappings or PublishedRows,
    and its `evaluation`) and the summary.json the runner's summary module builds from them."""
    path.mkdir(parents=True, exist_ok=True)
    frame = pd.DataFrame(rows)
    frame.to_parquet(path / "results.parquet", index=False)
    if tests is None:
        tests = {}
        for c in cells:
            keys = frame.loc[frame["cell"] == c["name"], ["dataset", "scene", "test"]].drop_duplicates()
            tests[c["name"]] = [{"label": t, "key": f"{d}/{s}", "dataset": d, "scene": s} for d, s, t in keys.itertuples(index=False)]
    run = {
        "run_format_version": 2, "missing_tests": [], "tests": {c["name"]: tests.get(c["name"], []) for c in cells},
        "protocol": {"name": "handmade", "cells": cells, "prior": {"rotation_deg": 5.0, "translation_m": 0.1, "seed": 0, "sweep": []}},
        "methods": {m: {"name": m, "uses_ground_truth": m == "oracle", "config": {}, "inputs": []} for m in methods},
        "published": [to_mapping(r) if isinstance(r, PublishedRow) else r for r in published],
    }
    summary = {**run_summary(run, frame, evaluation, {}), **(summary_extra or {})}
    (path / "summary.json").write_text(json.dumps(summary))
    config = {"data": str(data) if data else "", "versions": {"numpy": np.__version__}, "evaluation": evaluation.to_dict(), "run": run}
    (path / "config.json").write_text(json.dumps(config))
    return path


def block_values(table, corner):
    """A table's block by corner label, and its rows' values by method."""
    block = next(b for b in table.blocks if b.corner == corner)
    return block, {r.method: r.values for r in block.rows}
