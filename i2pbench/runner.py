"""The benchmark runner behind `i2pbench run` and `i2pbench train`.

It expands a protocol into jobs (`runplan`), trains what needs training, then predicts and scores every
test sample: each method sees a `SampleView` (no GT) and a seeded pose prior; the runner estimates the
pose from the correspondences with the shared `estimate_pose` (through `evaluate.score_sample`) unless
the method returns its own; an exception on one sample is recorded as a failed registration with its
message and the run goes on. Results are written per job under RUN/jobs/<hash>/ (a rerun skips
finished jobs), then gathered into RUN/results.parquet and RUN/summary.json. The layout is described
in docs/readme/run.md.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__
from .config import ConfigError, to_mapping
from .evaluate import EvalConfig, definitions, json_ready, results_frame, score_sample, summarize, unanswered_row
from .executor import EXECUTORS, map_tasks
from .geometry import perturb_pose, seed_for
from .method import FitConfig, MissingPrediction, SampleView
from .metrics import metric_scale
from .predictions import Prediction as BasePrediction
from .protocol import Cell, Protocol
from .reader import SampleReader
from .runplan import DataIndex, FitJob, Job, MethodSpec, Plan, TestScene, TrainSamples, make_plan, resolve_methods
from .sample import Sample
from .store import parameters_key, write_frame_atomic, write_json_atomic

log = logging.getLogger(__name__)

RUN_FORMAT_VERSION = 1
CONFIG_FILE, RESULTS_FILE, SUMMARY_FILE = "config.json", "results.parquet", "summary.json"
JOB_RESULTS, JOB_SPEC, FIT_DONE = "results.parquet", "job.json", "fit.json"
FAILURE_STATUSES = ("method_error", "missing")  # a method raised, or had no answer
MAX_LISTED_FAILURES = 200


class RunConfigError(ConfigError):
    """The RUN directory holds results of another configuration (rerun with --overwrite to replace them)."""


def versions() -> dict[str, str]:
    """Versions of the packages that decide the numbers (read from package metadata, without importing)."""
    out = {"i2pbench": __version__, "python": platform.python_version()}
    for name, dist in (("numpy", "numpy"), ("torch", "torch"), ("opencv", "opencv-python-headless"), ("pyarrow", "pyarrow"), ("pandas", "pandas"), ("scipy", "scipy")):
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


# ---------------------------------------------------------------- one sample, one job


def _run_method(method, sample: Sample, prior: np.ndarray) -> tuple[BasePrediction, float]:
    """The method's prediction for a sample and the wall time of `predict` (GT only for privileged methods)."""
    subject = sample if method.uses_ground_truth else SampleView(sample)
    start = time.perf_counter()
    prediction = method.predict(subject, prior)
    elapsed = time.perf_counter() - start
    if not isinstance(prediction, BasePrediction):
        raise TypeError(f"predict returned {type(prediction).__name__}, expected an i2pbench.method.Prediction")
    if prediction.sample_id != sample.sample_id:
        raise ValueError(f"predict answered sample {prediction.sample_id!r} for {sample.sample_id!r}")
    return prediction, elapsed


def score_with_method(method, sample: Sample, job: Job, config: EvalConfig, save_to: Path | None = None) -> dict[str, Any]:
    """The results row of one test sample: prior, predict, pose (unless given) and metrics, with timings.
    With `save_to`, the correspondences are also saved there as an .npz (pixels, points, scores, cell)."""
    rng = np.random.default_rng(seed_for(sample.sample_id, job.prior_seed))
    # The prior's translation noise is in metres; a rescaled cloud (KITTI --max-depth-scale) has other units.
    prior = perturb_pose(sample.T_cam_from_cloud, job.prior.rotation_deg, job.prior.translation_m / metric_scale(sample), rng)
    timings: dict[str, float] = {}
    try:
        prediction, elapsed = _run_method(method, sample, prior)
    except MissingPrediction as exc:
        row = unanswered_row(sample, config, "missing", str(exc))
        row["error_type"] = type(exc).__name__
    except Exception as exc:  # any failure inside the method is that sample's failed registration
        log.debug("%s failed on %s", job.method.name, sample.sample_id, exc_info=True)
        row = unanswered_row(sample, config, "method_error", f"{type(exc).__name__}: {exc}")
        row["error_type"] = type(exc).__name__
    else:
        row = score_sample(sample, prediction.pixels, prediction.points, prediction.T_cam_from_cloud, config)
        # the method's own stages, then the runner's: `predict` (wall time) and `pose` (PnP, when it ran)
        timings = {**getattr(prediction, "timings", {}), "predict": elapsed}
        pose_s = row.pop("time_pose_s", 0.0)
        if row["pose_source"] == "estimated":
            timings["pose"] = pose_s
        method_s = elapsed if prediction.runtime_s is None else float(prediction.runtime_s)
        row["runtime_s"] = method_s + pose_s
        row["error_type"] = ""
        if save_to is not None and len(prediction.pixels):
            write_correspondences(save_to, sample.sample_id, prediction, job.cell)
    row.update({f"time_{stage}_s": float(seconds) for stage, seconds in timings.items()})
    row["gt_is_identity"] = bool(np.allclose(sample.T_cam_from_cloud, np.eye(4), atol=1e-9))
    return row


def correspondence_file(folder: Path, sample_id: str) -> Path:
    """RUN/correspondences/<method>/<sample id with '/' as '__'>.npz."""
    return folder / f"{sample_id.replace('/', '__')}.npz"


def write_correspondences(folder: Path, sample_id: str, prediction: BasePrediction, cell: str) -> None:
    """Write a prediction's correspondences (for the report's pictures) atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    path = correspondence_file(folder, sample_id)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    scores = np.ones(len(prediction.pixels), np.float32) if prediction.scores is None else prediction.scores
    np.savez(tmp, pixels=prediction.pixels, points=prediction.points, scores=scores, cell=np.array(cell))
    os.replace(tmp, path)


def execute_job(job: Job) -> str:
    """Run one prediction job and write RUN/jobs/<key>/results.parquet atomically (then job.json)."""
    method = job.method.instantiate()
    if job.model_dir is not None:
        method.load(Path(job.model_dir))
    config = EvalConfig.from_dict(job.evaluation)
    reader = SampleReader(job.data, datasets=[job.test.dataset], scenes=[job.test.scene], sample_ids=list(job.test.sample_ids))
    pictured = set(sorted(job.test.sample_ids)[: job.save_correspondences])
    folder = Path(job.correspondences_dir) if job.correspondences_dir else None
    rows = [score_with_method(method, s, job, config, folder if s.sample_id in pictured else None) for s in reader]
    found = {r["sample_id"] for r in rows}
    lost = sorted(set(job.test.sample_ids) - found)
    if lost:
        raise FileNotFoundError(f"{job.data}: {len(lost)} sample(s) of {job.test.key} vanished since planning, e.g. {lost[0]}")
    frame = results_frame(rows)
    frame.insert(0, "method", job.method.name)
    frame.insert(1, "cell", job.cell)
    frame.insert(2, "test", job.test.label)
    frame["prior_rotation_deg"] = job.prior.rotation_deg
    frame["prior_translation_m"] = job.prior.translation_m
    frame["prior_level"] = "main" if job.main else "sweep"
    frame["privileged"] = job.method.uses_ground_truth
    frame["job"] = job.key
    job_dir = Path(job.job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)
    write_frame_atomic(job_dir / JOB_RESULTS, frame)
    spec = {"key": job.key, "method": job.method.describe(), "name": job.method.name, "cell": job.cell, "test": to_mapping(job.test), "prior": to_mapping(job.prior), "prior_seed": job.prior_seed, "evaluation": job.evaluation}
    write_json_atomic(job_dir / JOB_SPEC, spec)
    return job.key


def execute_fit(job: FitJob) -> str:
    """Train one method on one training set into its model folder; marks it done with fit.json."""
    method = job.method.instantiate()
    model_dir = Path(job.model_dir)
    model_dir.mkdir(parents=True, exist_ok=True)
    samples = TrainSamples(job.data, job.selections)
    start = time.perf_counter()
    try:
        method.fit(samples, FitConfig(protocol=job.protocol, cell=job.cell, seed=job.seed, device=job.device), model_dir)
    except Exception as exc:
        raise RuntimeError(f"training {job.method.name} for cell '{job.cell}' failed: {type(exc).__name__}: {exc}") from exc
    write_json_atomic(model_dir / FIT_DONE, {"method": job.method.describe(), "cell": job.cell, "n_samples": len(samples), "seconds": time.perf_counter() - start, "versions": versions()})
    return job.key


# ---------------------------------------------------------------- the run directory


def _differences(old: Any, new: Any, path: str = "") -> list[str]:
    """Human-readable paths where two JSON-like values differ."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new)):
            out += _differences(old.get(key, "<absent>"), new.get(key, "<absent>"), f"{path}.{key}" if path else str(key))
        return out
    return [] if old == new else [f"{path}: {json.dumps(old, default=str)[:80]} -> {json.dumps(new, default=str)[:80]}"]


def check_run_config(run_dir: Path, resolved: dict[str, Any], overwrite: bool) -> None:
    """Refuse a RUN whose stored config differs from `resolved` unless `overwrite` is set."""
    path = run_dir / CONFIG_FILE
    if overwrite or not path.exists():
        return
    stored = json.loads(path.read_text()).get("resolved")
    if stored == resolved:
        return
    diff = _differences(stored, resolved)
    shown = "\n  ".join(diff[:12]) + (f"\n  ... and {len(diff) - 12} more" if len(diff) > 12 else "")
    raise RunConfigError(f"{run_dir} holds results of another configuration; differences (stored -> new):\n  {shown}\nUse another --out, or --overwrite to replace them.")


def remove_stale(run_dir: Path, plan: Plan) -> int:
    """Delete job results, models and saved correspondences that the plan does not use (after
    --overwrite); returns how many folders went."""
    keep = {Path(j.job_dir).name for j in plan.jobs}
    keep_models = {Path(f.model_dir) for f in plan.fit_jobs}
    keep_pictures = {j.method.name for j in plan.jobs if j.save_correspondences}
    removed = 0
    for folder in (run_dir / "correspondences").glob("*"):
        if folder.name not in keep_pictures:
            shutil.rmtree(folder)
            removed += 1
    for job_dir in (run_dir / "jobs").glob("*"):
        if job_dir.name not in keep:
            shutil.rmtree(job_dir)
            removed += 1
    for model_dir in (run_dir / "models").glob("*/*"):
        if model_dir not in keep_models:
            shutil.rmtree(model_dir)
            removed += 1
    return removed


def _resolved_config(protocol: Protocol, methods: Sequence[MethodSpec], index: DataIndex, plan: Plan, options: dict[str, Any]) -> dict[str, Any]:
    scenes = sorted({(j.test.dataset, j.test.scene) for j in plan.jobs} | {(d, s) for f in plan.fit_jobs for d, s, _ in f.selections})
    protocol_dict = protocol.to_dict()
    protocol_dict.pop("source")
    resolved = {
        "run_format_version": RUN_FORMAT_VERSION,
        "protocol": protocol_dict,
        "methods": {m.name: m.describe() for m in methods},
        "options": options,
        "data": parameters_key({f"{d}/{s}": index.fingerprint(d, s) for d, s in scenes}),
    }
    return json.loads(json.dumps(json_ready(resolved), default=str))  # as it reads back from config.json


# ---------------------------------------------------------------- summary


def _runtime_block(rows: pd.DataFrame) -> dict[str, float]:
    """Mean seconds per sample of the whole method (`runtime_s`) and of each stage (`time_<stage>_s`)."""
    columns = ["runtime_s"] + sorted(c for c in rows.columns if c.startswith("time_") and c.endswith("_s"))
    answered = rows[~rows["status"].isin(FAILURE_STATUSES)]
    return {c: float(np.nanmean(answered[c])) if answered[c].notna().any() else float("nan") for c in columns}


IDENTITY_WARN_SHARE = 0.25  # warn when at least this share of a dataset's test samples has an identity GT pose


def leak_report(protocol: Protocol, index: DataIndex, plan: Plan, results: pd.DataFrame) -> tuple[bool, list[str], list[str]]:
    """(leaking, reasons, warnings). A zero-noise main prior leaks the GT pose. On test data prepared with
    `single` pairing (every GT pose is the identity) any method that assumes the identity is right: with
    a zero-noise prior the answer is known before any prediction, otherwise it is a warning. Datasets
    where a large share of samples has identity GT (e.g. the anchor images of short fragments) warn too."""
    datasets = sorted({t.dataset for tests in plan.tests.values() for t in tests})
    share = results.groupby("dataset")["gt_is_identity"].mean()
    single = sorted(d for d in datasets if index.pairing(d) == "single" or share.get(d, 0.0) == 1.0)
    partial = {d: float(share[d]) for d in datasets if d not in single and share.get(d, 0.0) >= IDENTITY_WARN_SHARE}
    reasons, warnings = [], []
    if protocol.prior.main.is_zero:
        reasons.append("the pose prior has zero noise, so the prior handed to every method IS the ground-truth pose (identity-prior scores RR = 1)")
        if single:
            reasons.append(f"and the test data {single} has identity GT poses (single pairing): the answer is known before any prediction")
    elif single:
        warnings.append(
            f"test data {single} has identity GT poses (single pairing, as the Hg-I2P demo code): a method that assumes the identity "
            "instead of using the perturbed prior would score RR = 1; such results are not meaningful"
        )
    for dataset, value in partial.items():
        warnings.append(f"{100 * value:.0f}% of the {dataset} test samples have an identity GT pose (the anchor image of each fragment): a method that assumes the identity registers those")
    return bool(reasons), reasons, warnings


def _cell_block(rows: pd.DataFrame, cell: Cell, tests: Sequence[TestScene], config: EvalConfig) -> dict[str, Any]:
    """evaluate's summary of one method's rows in one cell, with the test columns' labels and runtimes."""
    block = summarize(rows, config) if len(rows) else {"overall": {}, "datasets": {}, "scenes": {}}
    for test in tests:
        if test.key in block["scenes"]:
            block["scenes"][test.key]["label"] = test.label
    return {
        "label": cell.label or cell.name,
        "overall": block["overall"],
        "datasets": block["datasets"],
        "scenes": block["scenes"],
        "tests": [{"label": t.label, "key": t.key, "dataset": t.dataset, "scene": t.scene, "n_samples": len(t.sample_ids)} for t in tests],
        "runtime": _runtime_block(rows) if len(rows) else {},
    }


def _sweep_levels(rows: pd.DataFrame, protocol: Protocol) -> list[dict[str, Any]]:
    """The overall block of one method and cell at every prior level, by increasing noise."""
    levels = []
    for level in sorted(protocol.prior.levels, key=lambda p: (p.rotation_deg, p.translation_m)):
        at = rows[(rows["prior_rotation_deg"] == level.rotation_deg) & (rows["prior_translation_m"] == level.translation_m)]
        overall = summarize(at, protocol.evaluation)["overall"] if len(at) else {}
        levels.append({"rotation_deg": level.rotation_deg, "translation_m": level.translation_m, "main": level == protocol.prior.main, "overall": overall})
    return levels


def _failures(results: pd.DataFrame) -> dict[str, Any]:
    failed = results[results["status"].isin(FAILURE_STATUSES)]
    by_method_cell: dict[str, dict[str, int]] = {}
    for (method, cell), group in failed.groupby(["method", "cell"]):
        by_method_cell.setdefault(method, {})[cell] = len(group)
    listed = failed[["method", "cell", "sample_id", "status", "message"]].head(MAX_LISTED_FAILURES).to_dict("records")
    return {"count": int(len(failed)), "by_method_cell": by_method_cell, "listed": listed}


def build_summary(protocol: Protocol, methods: Sequence[MethodSpec], plan: Plan, results: pd.DataFrame, index: DataIndex, run_info: dict[str, Any]) -> dict[str, Any]:
    """summary.json: evaluate's summary per method and cell at the main prior, the prior sweep, failures, leaks."""
    main = results[results["prior_level"] == "main"]
    out_methods: dict[str, Any] = {}
    sweep: dict[str, Any] = {}
    for method in methods:
        cells = {}
        for cell in protocol.cells:
            cells[cell.name] = _cell_block(main[(main["method"] == method.name) & (main["cell"] == cell.name)], cell, plan.tests[cell.name], protocol.evaluation)
            if protocol.prior.sweep:
                rows = results[(results["method"] == method.name) & (results["cell"] == cell.name)]
                sweep.setdefault(method.name, {})[cell.name] = _sweep_levels(rows, protocol)
        out_methods[method.name] = {"uses_ground_truth": method.uses_ground_truth, "config": method.config, "cells": cells}
    leaking, reasons, warnings = leak_report(protocol, index, plan, results)
    tests = {c: [{"label": t.label, "key": t.key} for t in ts] for c, ts in plan.tests.items()}
    prior = protocol.prior
    return json_ready(
        {
            "run_format_version": RUN_FORMAT_VERSION,
            "protocol": {**protocol.to_dict(), "tests": tests, "missing_tests": plan.missing},
            "definitions": {
                **definitions(protocol.evaluation),
                "prior": f"Pose prior: the GT pose composed with a rotation of exactly {prior.rotation_deg} deg about a random axis and a translation of exactly {prior.translation_m} m in a random direction, drawn per sample from seed_for(sample_id, {prior.seed}).",
                "runtime_s": "Seconds per sample: the method's predict (or the runtime a predictions file states) plus the runner's PnP when the method gives no pose; time_<stage>_s: the method's own stages, time_predict_s and time_pose_s.",
                "privileged": "Methods with uses_ground_truth = true (oracle) read the GT on purpose: upper bounds and metric checks, not competitors.",
            },
            "leaking": leaking,
            "leak_reasons": reasons,
            "warnings": warnings,
            "methods": out_methods,
            "prior_sweep": sweep,
            "failures": _failures(results),
            **run_info,
        }
    )


# ---------------------------------------------------------------- the whole run


@dataclass
class RunResult:
    """What `run_benchmark` did and where it wrote it."""

    run_dir: Path
    results: pd.DataFrame
    summary: dict[str, Any]
    jobs_run: int
    jobs_skipped: int
    fits_run: int
    fits_skipped: int


def _progress(iterable, total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="job", disable=not enabled)


def run_benchmark(
    protocol: Protocol,
    data: str | os.PathLike,
    out: str | os.PathLike,
    methods: Sequence[str],
    method_configs: Mapping[str, Mapping[str, Any]] | None = None,
    executor: str = "local",
    workers: int = 1,
    overwrite: bool = False,
    device: str = "cpu",
    fit_only: bool = False,
    progress: bool = False,
    save_correspondences: int = 2,
) -> RunResult:
    """Run (or resume) a protocol for the methods; see the module docstring. With `fit_only` only the
    training jobs run and nothing but RUN/models is written. `save_correspondences` = K keeps the
    correspondences of the first K samples of each test scene (main prior) for the report's pictures."""
    if executor not in EXECUTORS or workers < 1:
        raise ConfigError(f"executor must be one of {EXECUTORS} and workers at least 1, got {executor!r} and {workers}")
    run_dir = Path(out)
    specs = resolve_methods(list(methods), protocol, method_configs or {})
    index = DataIndex(data)
    plan = make_plan(protocol, specs, index, run_dir.resolve(), device, save_correspondences)
    if not plan.jobs:
        raise ConfigError(f"protocol {protocol.name}: none of its test scenes is in {data} (missing: {plan.missing})")
    for lost in plan.missing:
        log.warning("protocol %s, cell %s: no %s/%s samples of split(s) %s in %s", protocol.name, lost["cell"], lost["dataset"], lost["scene"], lost["splits"], data)
    resolved = _resolved_config(protocol, specs, index, plan, {"save_correspondences": save_correspondences})
    package_versions = versions()
    if not fit_only:
        check_run_config(run_dir, resolved, overwrite)
        run_dir.mkdir(parents=True, exist_ok=True)
        if overwrite:
            for path in (run_dir / RESULTS_FILE, run_dir / SUMMARY_FILE):
                path.unlink(missing_ok=True)
            log.info("%s: removed %d stale job, model and correspondence folders", run_dir, remove_stale(run_dir, plan))
        write_json_atomic(run_dir / CONFIG_FILE, {"resolved": resolved, "protocol_source": protocol.source, "data": str(Path(data).resolve()), "versions": package_versions})

    todo_fits = [f for f in plan.fit_jobs if not (Path(f.model_dir) / FIT_DONE).exists()]
    for _ in _progress(map_tasks(execute_fit, todo_fits, executor, workers), len(todo_fits), "training", progress):
        pass
    todo = [] if fit_only else [j for j in plan.jobs if not (Path(j.job_dir) / JOB_RESULTS).exists()]
    for _ in _progress(map_tasks(execute_job, todo, executor, workers), len(todo), "jobs", progress):
        pass
    result = RunResult(run_dir, pd.DataFrame(), {}, len(todo), len(plan.jobs) - len(todo), len(todo_fits), len(plan.fit_jobs) - len(todo_fits))
    if fit_only:
        return result

    frames = [pd.read_parquet(Path(j.job_dir) / JOB_RESULTS) for j in plan.jobs]
    results = pd.concat(frames, ignore_index=True)
    write_frame_atomic(run_dir / RESULTS_FILE, results)
    run_info = {"versions": package_versions, "jobs": {"total": len(plan.jobs), "run": len(todo), "skipped": len(plan.jobs) - len(todo), "fits": len(plan.fit_jobs)}}
    result.results = results
    result.summary = build_summary(protocol, specs, plan, results, index, run_info)
    write_json_atomic(run_dir / SUMMARY_FILE, result.summary)
    return result
