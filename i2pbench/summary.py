"""Summaries of scored results, built in one place: per scene (means over its samples), per dataset and
overall (means over scenes, as 2D3D-MATR averages, or over all pairs under `averaging = "pairs"`), with
pair means, seeded bootstrap intervals, counts and the metric definitions; `run_summary` adds what a
benchmark RUN knows (methods, cells, each method's pool over all cells, prior sweep, failures, leak
flags). Used by `evaluate`, `run`, `score` and `report`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from .evaluate import SCENE_MEAN_METRICS, EvalConfig, definitions
from .geometry import seed_for
from .sandbox import LANDLOCK, PROCESS_ONLY, SANDBOX_LEVELS


def _nanmean(values: pd.Series | np.ndarray) -> float:
    values = np.asarray(values, np.float64)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else float("nan")


def _pair_block(rows: pd.DataFrame, config: EvalConfig) -> dict[str, Any]:
    """Means over the samples of one group (a scene, or all pairs of a block for the `_pairs` keys);
    RRE is the column of the RRE definition in force."""
    registered = rows[rows["RR"] == 1]
    rre = config.rre_column
    block: dict[str, Any] = {name: _nanmean(rows[name]) for name in SCENE_MEAN_METRICS}
    block.update(
        RMSE=_nanmean(rows["RMSE"]),
        RRE=_nanmean(registered[rre]),
        RTE=_nanmean(registered["RTE"]),
        RRE_all=_nanmean(rows[rre]),
        RTE_all=_nanmean(rows["RTE"]),
        runtime_s=_nanmean(rows["runtime_s"]),
    )
    return block


def _counts(rows: pd.DataFrame) -> dict[str, Any]:
    return {
        "n_samples": int(len(rows)),
        "n_failed": int((rows["status"] != "ok").sum()),
        "n_registered": int((rows["RR"] == 1).sum()),
        "status_counts": {k: int(v) for k, v in rows["status"].value_counts().sort_index().items()},
    }


def bootstrap_ci(groups: list[np.ndarray], n_boot: int, level: float, seed: int) -> list[float]:
    """Percentile interval of the mean over groups of each group's mean, resampling samples with
    replacement inside each group (NaNs dropped; groups left empty are left out)."""
    groups = [g[np.isfinite(g)] for g in (np.asarray(g, np.float64) for g in groups)]
    groups = [g for g in groups if len(g)]
    if not groups or n_boot == 0:
        return [float("nan"), float("nan")]
    rng = np.random.default_rng(seed)
    means = np.stack([g[rng.integers(0, len(g), (n_boot, len(g)))].mean(axis=1) for g in groups], axis=1)
    stat = means.mean(axis=1)
    alpha = (1 - level) / 2
    lo, hi = np.quantile(stat, [alpha, 1 - alpha])
    return [float(lo), float(hi)]


def _intervals(by_scene: list[pd.DataFrame], name: str, config: EvalConfig) -> dict[str, list[float]]:
    """`RR_ci`, `IR_ci`, `IR_px_ci` of a block from its scenes' rows, seeded by the block name."""
    return {
        f"{metric}_ci": bootstrap_ci([g[metric].to_numpy() for g in by_scene], config.bootstrap_samples, config.ci_level, seed_for(f"{name}:{metric}", config.seed))
        for metric in ("RR", "IR", "IR_px")
    }


def _thresholds_used(rows: pd.DataFrame) -> float | list[float]:
    """The RR threshold(s) the rows were scored with."""
    values = sorted({float(v) for v in rows["rr_threshold"]})
    return values[0] if len(values) == 1 else values


def _block(rows: pd.DataFrame, scene_blocks: list[dict[str, Any]], name: str, config: EvalConfig, scene_keys: Sequence[str] = ("dataset", "scene")) -> dict[str, Any]:
    """A dataset or overall block: metrics as means over its scenes (grouped by `scene_keys`), or over
    all its pairs under `averaging = "pairs"`, plus pair means and intervals of the same statistic."""
    pairs = _pair_block(rows, config)
    if config.averaging == "pairs":
        block: dict[str, Any] = dict(pairs)
        groups = [rows]
    else:
        block = {key: _nanmean(np.array([s[key] for s in scene_blocks], np.float64)) for key in pairs}
        groups = [g for _, g in rows.groupby(list(scene_keys), sort=True)]
    block.update(_counts(rows))
    block["n_scenes"] = len(scene_blocks)
    block.update({f"{k}_pairs": v for k, v in pairs.items() if k != "runtime_s"})
    block.update(_intervals(groups, name, config))
    block["rr_threshold"] = _thresholds_used(rows)
    return block


def summarize(results: pd.DataFrame, config: EvalConfig) -> dict[str, Any]:
    """`{"overall", "datasets", "scenes", "definitions", "config"}` from a results table. Scene blocks are
    means over their samples; dataset and overall blocks are means over scenes, with `*_pairs` means over
    samples; `RR_ci`, `IR_ci`, `IR_px_ci` are seeded stratified-bootstrap intervals of those scene means.
    Per-sample values (RR included) are used as scored; `config` gives the averaging, the RRE column,
    the bootstrap and the definitions."""
    scenes: dict[str, dict[str, Any]] = {}
    for (dataset, scene), rows in results.groupby(["dataset", "scene"], sort=True):
        name = f"{dataset}/{scene}"
        scenes[name] = {**_pair_block(rows, config), **_counts(rows), **_intervals([rows], name, config), "dataset": dataset, "rr_threshold": _thresholds_used(rows)}
    datasets = {
        dataset: _block(rows, [b for b in scenes.values() if b["dataset"] == dataset], dataset, config)
        for dataset, rows in results.groupby("dataset", sort=True)
    }
    overall = _block(results, list(scenes.values()), "overall", config) if len(results) else _counts(results)
    return json_ready({"overall": overall, "datasets": datasets, "scenes": scenes, "definitions": definitions(config), "config": config.to_dict()})


def json_ready(value: Any) -> Any:
    """`value` with NaN/inf floats as None and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def format_cell(value: Any, digits: int = 3) -> str:
    """A summary value as a table cell: `-` for None, floats to `digits` decimals, lists element-wise."""
    if value is None:
        return "-"
    if isinstance(value, list):
        return "[" + ", ".join(format_cell(v, digits) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def summary_table(summary: dict[str, Any], tablefmt: str = "simple") -> str:
    """The terminal table: one row per scene, then per dataset (mean over its scenes), then overall."""
    from tabulate import tabulate

    keys = ("n_samples", "n_failed", "IR", "IR_px", "FMR", "RR", "RR_ci", "RMSE", "RRE", "RTE")
    digits = {"RMSE": 4, "RTE": 4, "RRE": 2}

    def cells(block: dict[str, Any]) -> list[str]:
        return [format_cell(block.get(k), digits.get(k, 3)) for k in keys]

    rows = [[name, *cells(block)] for name, block in summary["scenes"].items()]
    rows += [[f"{name} (mean of scenes)", *cells(block)] for name, block in summary["datasets"].items()]
    if summary["overall"].get("n_samples"):
        rows.append(["overall (mean of scenes)", *cells(summary["overall"])])
    level = int(round(100 * summary.get("config", {}).get("ci_level", 0.95)))
    headers = ["block", "n", "failed", "IR", "IR_px", "FMR", "RR", f"RR {level}% CI", "RMSE (m)", "RRE (deg)", "RTE (m)"]
    return tabulate(rows, headers=headers, tablefmt=tablefmt, disable_numparse=True)




# ---------------------------------------------------------------- the summary of a benchmark RUN

FAILURE_STATUSES = ("method_error", "missing", "timeout")  # the method gave no answer
MAX_LISTED_FAILURES = 200


def runtime_block(rows: pd.DataFrame) -> dict[str, float]:
    """Mean seconds per answered sample of the whole method (`runtime_s`) and of each stage (`time_<stage>_s`),
    leaving out each worker's first call (loading, warm-up), whose mean is `time_warmup_s`."""
    columns = ["runtime_s"] + sorted(c for c in rows.columns if c.startswith("time_") and c.endswith("_s"))
    answered = rows[~rows["status"].isin(FAILURE_STATUSES)]
    warm_up = answered["time_warmup_s"].notna() if "time_warmup_s" in answered else np.zeros(len(answered), bool)
    return {c: _nanmean(answered.loc[warm_up, c] if c == "time_warmup_s" else answered.loc[~warm_up, c]) for c in columns}


def leak_report(main_prior_is_zero: bool, results: pd.DataFrame) -> tuple[bool, list[str], list[str]]:
    """(leaking, reasons, warnings): a zero-noise main prior hands every method the GT pose; a test sample
    whose GT pose is within 1 degree and 1 cm of the identity lets a method that answers the identity register it."""
    reasons, warnings = [], []
    if main_prior_is_zero:
        reasons.append("the pose prior has zero noise, so the prior handed to every method IS the ground-truth pose (identity-prior scores RR = 1)")
    near = results.drop_duplicates("sample_id")
    n_near = int(near["gt_near_identity"].sum()) if "gt_near_identity" in near else 0
    if n_near:
        examples = ", ".join(near.loc[near["gt_near_identity"], "sample_id"].head(3))
        warnings.append(f"{n_near} test sample(s) have a GT pose within 1 deg and 1 cm of the identity (e.g. {examples}): a method that answers the identity registers them; prepare the data again with this version (`i2pbench validate` lists them)")
    return bool(reasons), reasons, warnings


def _cell_block(rows: pd.DataFrame, cell: dict[str, Any], tests: list[dict[str, Any]], config: EvalConfig) -> dict[str, Any]:
    """The summary of one method row's results in one cell, with the test columns' labels and runtimes."""
    block = summarize(rows, config) if len(rows) else {"overall": {}, "datasets": {}, "scenes": {}}
    for test in tests:
        if test["key"] in block["scenes"]:
            block["scenes"][test["key"]]["label"] = test["label"]
    return {
        "label": cell.get("label") or cell["name"],
        "overall": block["overall"],
        "datasets": block["datasets"],
        "scenes": block["scenes"],
        "tests": tests,
        "runtime": runtime_block(rows) if len(rows) else {},
    }


def pooled_block(rows: pd.DataFrame, config: EvalConfig, name: str) -> dict[str, Any]:
    """One method row's results over every cell at the main prior as one block (the supplement's
    "mean over the cross-scene setting"): each (cell, test scene) is one of its scenes, i.e. one column
    of the tables, so under scene-then-dataset averaging it is the mean over all the tables' columns."""
    if not len(rows):
        return {}
    groups = rows.groupby(["cell", "dataset", "scene"], sort=True)
    scene_blocks = [_pair_block(g, config) for _, g in groups]
    return _block(rows, scene_blocks, name, config, scene_keys=("cell", "dataset", "scene"))


def _sweep_levels(rows: pd.DataFrame, levels: Sequence[tuple[float, float]], main: tuple[float, float], config: EvalConfig) -> list[dict[str, Any]]:
    """The overall block of one method row and cell at every prior level, by increasing noise."""
    out = []
    for rotation, translation in sorted(levels):
        at = rows[(rows["prior_rotation_deg"] == rotation) & (rows["prior_translation_m"] == translation)]
        overall = summarize(at, config)["overall"] if len(at) else {}
        out.append({"rotation_deg": rotation, "translation_m": translation, "main": (rotation, translation) == main, "overall": overall})
    return out


def _failures(results: pd.DataFrame) -> dict[str, Any]:
    failed = results[results["status"].isin(FAILURE_STATUSES)]
    by_method_cell: dict[str, dict[str, int]] = {}
    for (method, cell), group in failed.groupby(["method", "cell"]):
        by_method_cell.setdefault(method, {})[cell] = len(group)
    listed = failed[["method", "cell", "sample_id", "status", "message"]].head(MAX_LISTED_FAILURES).to_dict("records")
    return {"count": int(len(failed)), "by_method_cell": by_method_cell, "listed": listed}


def prior_levels(prior: dict[str, Any]) -> tuple[tuple[float, float], list[tuple[float, float]]]:
    """(main level, all levels: main first, then the sweep levels not equal to it) of a protocol's prior table."""
    main = (float(prior["rotation_deg"]), float(prior["translation_m"]))
    levels = [main] + [(float(r), float(t)) for r, t in prior.get("sweep", [])]
    return main, list(dict.fromkeys(levels))


def run_summary(run: dict[str, Any], results: pd.DataFrame, config: EvalConfig, run_info: dict[str, Any]) -> dict[str, Any]:
    """summary.json of a RUN from what config.json records (`run`: protocol, method rows, tests per cell,
    missing tests), its scored results and the evaluation settings: per method row and cell the summary
    at the main prior and pooled over the cells (`pooled_block`), the prior sweep, failures, leak flags
    and the metric definitions."""
    protocol, tests = run["protocol"], run["tests"]
    main, levels = prior_levels(protocol["prior"])
    at_main = results[results["prior_level"] == "main"]
    methods: dict[str, Any] = {}
    sweep: dict[str, Any] = {}
    for label, entry in run["methods"].items():
        cells = {}
        for cell in protocol["cells"]:
            cells[cell["name"]] = _cell_block(at_main[(at_main["method"] == label) & (at_main["cell"] == cell["name"])], cell, tests[cell["name"]], config)
            if len(levels) > 1:
                rows = results[(results["method"] == label) & (results["cell"] == cell["name"])]
                sweep.setdefault(label, {})[cell["name"]] = _sweep_levels(rows, levels, main, config)
        rows = results[results["method"] == label]
        isolated = bool(rows["isolated"].all()) if "isolated" in rows and len(rows) else True
        sandbox = min(rows["sandbox"], key=SANDBOX_LEVELS.index) if "sandbox" in rows and len(rows) else LANDLOCK  # its least protected row's
        pooled = pooled_block(at_main[at_main["method"] == label], config, f"{label}:pooled")
        methods[label] = {"method": entry["name"], "uses_ground_truth": entry["uses_ground_truth"], "inputs": entry.get("inputs", []), "isolated": isolated, "sandbox": sandbox, "config": entry["config"], "cells": cells, "pooled": pooled}
    leaking, reasons, warnings = leak_report(main == (0.0, 0.0), results)
    in_process = [label for label, entry in methods.items() if not entry["isolated"] and not entry["uses_ground_truth"]]
    if in_process:
        warnings.append(f"method(s) {in_process} ran in the runner's process (--in-process), not isolated: they could reach the ground truth, so their numbers are for debugging, not comparison")
    unconfined = [label for label, entry in methods.items() if entry["sandbox"] == PROCESS_ONLY]
    if unconfined:
        warnings.append(f"method(s) {unconfined} ran in isolated workers without a file-system sandbox (the kernel has no Landlock): a method that searched the disk could have read the data root")
    prior = protocol["prior"]
    return json_ready(
        {
            "run_format_version": run["run_format_version"],
            "protocol": {**protocol, "evaluation": config.to_dict(), "tests": {c: [{"label": t["label"], "key": t["key"]} for t in ts] for c, ts in tests.items()}, "missing_tests": run["missing_tests"]},
            "definitions": {
                **definitions(config),
                "prior": f"Pose prior: the GT pose composed with a rotation of exactly {prior['rotation_deg']} deg about a random axis and a translation of exactly {prior['translation_m']} m in a random direction, drawn per sample from a seed that mixes the protocol seed ({prior['seed']}), the sample id and the GT pose itself (reproducible, but not computable without the answer).",
                "runtime_s": "Seconds per sample: the method's predict (or the runtime a predictions file states) plus the scorer's PnP when the method gives no pose; time_<stage>_s: the method's own stages, time_predict_s (the runner's wall time of predict) and time_pose_s (PnP).",
                "privileged": "Methods with uses_ground_truth = true (oracle) read the GT on purpose: upper bounds and metric checks, not competitors.",
                "pooled": "methods.<row>.pooled: the row's results in every cell at the main prior as one block, each (cell, test scene) one of its scenes: " + ("the mean over all its pairs." if config.averaging == "pairs" else "the mean over all the tables' columns (cell x test scene)."),
            },
            "leaking": leaking,
            "leak_reasons": reasons,
            "warnings": warnings,
            "methods": methods,
            "prior_sweep": sweep,
            "failures": _failures(results),
            **run_info,
        }
    )
