"""The benchmark runner behind `i2pbench run`, `train` and `score`: predict once, score many.

1. **plan** (`runplan`): the protocol expanded over the data into fit jobs (method x training set) and
   prediction jobs (method row x cell x test scene x prior level), each keyed by what decides its output;
2. **train** (`jobs.execute_fit`): every fit job not done yet, into the model store; a failed training is
   recorded for its method and cells and the run goes on;
3. **predict** (`jobs.execute_job`): every prediction job not done yet stores the method's raw answers
   in RUN/jobs/<key>/predictions.parquet; methods run isolated (`i2pbench.isolation`);
4. **score** (`scoring.score_jobs`, `summary.run_summary`): the stored predictions scored with the
   protocol's evaluation settings into RUN/results.parquet and RUN/summary.json. A change of those
   settings (or `i2pbench score RUN --rr-threshold ...`) re-scores without calling any method.
Every step runs on the configured executor (`i2pbench.executor`). The files are listed in `runfiles`.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from . import __version__
from .config import to_mapping
from .errors import ConfigError, NotFoundError, RunConfigError
from .evaluate import EvalConfig
from .executor import ExecutorConfig, map_tasks
from .jobs import FIT_DONE, execute_fit, execute_job
from .landlock import landlock_abi
from .protocol import Protocol
from .runfiles import RunFiles
from .runplan import DEFAULT_DATA, DataIndex, FitJob, MethodSpec, Plan, make_plan, resolve_methods
from .sandbox import PROCESS_ONLY, sandbox_level
from .scoring import score_jobs
from .store import parameters_key, write_frame_atomic, write_json_atomic
from .summary import json_ready, run_summary

log = logging.getLogger(__name__)

RUN_FORMAT_VERSION = 2


def versions() -> dict[str, str]:
    """Versions of the packages that decide the numbers (read from package metadata, without importing)."""
    out = {"i2pbench": __version__, "python": platform.python_version()}
    for name, dist in (("numpy", "numpy"), ("torch", "torch"), ("opencv", "opencv-python-headless"), ("pyarrow", "pyarrow"), ("pandas", "pandas"), ("scipy", "scipy")):
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def device_info(device: str) -> dict[str, str]:
    """The torch device the run used, with its name (e.g. the GPU model) and the torch version."""
    info = {"device": device, "name": platform.processor() or platform.machine()}
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"--device {device}: torch {torch.__version__} sees no CUDA device")
        info["name"] = torch.cuda.get_device_name(torch.device(device))
        info["torch"] = torch.__version__
    return info


# ---------------------------------------------------------------- the run directory


def _differences(old: Any, new: Any, path: str = "") -> list[str]:
    """Human-readable paths where two JSON-like values differ."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new)):
            out += _differences(old.get(key, "<absent>"), new.get(key, "<absent>"), f"{path}.{key}" if path else str(key))
        return out
    return [] if old == new else [f"{path}: {json.dumps(old, default=str)[:80]} -> {json.dumps(new, default=str)[:80]}"]


def check_run_config(files: RunFiles, resolved: dict[str, Any], overwrite: bool) -> None:
    """Refuse a RUN whose stored configuration (what decides the predictions) differs from `resolved`
    unless `overwrite` is set; evaluation settings may change freely (they only re-score)."""
    if overwrite or not files.config.exists():
        return
    stored = json.loads(files.config.read_text()).get("resolved")
    if stored == resolved:
        return
    diff = _differences(stored, resolved)
    shown = "\n  ".join(diff[:12]) + (f"\n  ... and {len(diff) - 12} more" if len(diff) > 12 else "")
    raise RunConfigError(f"{files.root} holds results of another configuration; differences (stored -> new):\n  {shown}\nUse another --out, or --overwrite to replace them.")


def remove_stale(files: RunFiles, plan: Plan, models: Path) -> int:
    """Delete job folders the plan does not use (after --overwrite) and, in the default model store
    inside RUN only, model folders it does not use; a shared store (`--models DIR`) is never touched.
    Returns how many folders went."""
    keep = {Path(j.job_dir).name for j in plan.jobs}
    removed = 0
    for job_dir in files.jobs.glob("*"):
        if job_dir.name not in keep:
            shutil.rmtree(job_dir)
            removed += 1
    if models == files.models:
        keep_models = {Path(f.model_dir) for f in plan.fit_jobs}
        for model_dir in models.glob("*/*"):
            if model_dir not in keep_models:
                shutil.rmtree(model_dir)
                removed += 1
    return removed


def _resolved_config(protocol: Protocol, methods: Sequence[MethodSpec], data: Mapping[str, DataIndex], plan: Plan, isolated: bool, sandbox: str) -> dict[str, Any]:
    """What decides the predictions of a run (the drift check compares it): the protocol without its
    evaluation settings, the method rows, isolation, the sandbox level and the file hashes of the data it uses."""
    name_of = {str(index.root): name for name, index in data.items()}
    used = sorted({(j.data, j.test.dataset, j.test.scene) for j in plan.jobs} | {(f.data, d, s) for f in plan.fit_jobs for d, s, _ in f.selections})
    protocol_dict = protocol.to_dict()
    for key in ("source", "evaluation", "published"):  # scoring settings and reference numbers change no prediction
        protocol_dict.pop(key)
    resolved = {
        "run_format_version": RUN_FORMAT_VERSION,
        "protocol": protocol_dict,
        "methods": {m.label: m.describe() for m in methods},
        "isolated": isolated,
        "sandbox": sandbox,
        "data": parameters_key({f"{name_of[root]}:{d}/{s}": data[name_of[root]].fingerprint(d, s) for root, d, s in used}),
    }
    return json.loads(json.dumps(json_ready(resolved), default=str))  # as it reads back from config.json


def _tests(plan: Plan) -> dict[str, list[dict[str, Any]]]:
    return {cell: [{"label": t.label, "key": t.key, "dataset": t.dataset, "scene": t.scene, "n_samples": len(t.sample_ids)} for t in tests] for cell, tests in plan.tests.items()}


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
    fits_failed: dict[str, str] = field(default_factory=dict)


def _progress(outcomes, total: int, desc: str, enabled: bool):
    return tqdm(outcomes, total=total, desc=desc, unit="job", disable=not enabled)


def _check_inputs(data: Mapping[str, DataIndex], plan: Plan) -> None:
    """Stop before any work when a method needs segments and a scene it is tested or trained on has none."""
    indexes = {str(index.root): index for index in data.values()}
    used = {(j.data, j.test.dataset, j.test.scene, j.method.label) for j in plan.jobs if "segments" in j.method.cls.inputs}
    used |= {(f.data, d, s, f.method.label) for f in plan.fit_jobs if "segments" in f.method.cls.inputs for d, s, _ in f.selections}
    bare = sorted({(root, d, s) for root, d, s, _ in used if not indexes[root].has_segments(d, s)})
    if bare:
        needing = sorted({label for *_, label in used})
        root, d, s = bare[0]
        raise ConfigError(f"method(s) {needing} need seg2d/seg3d, but {len(bare)} scene(s) have none, e.g. {d}/{s} in {root}: run `i2pbench segment {root} --segmenter NAME` first")


def data_indexes(data: str | os.PathLike | Mapping[str, str | os.PathLike]) -> dict[str, DataIndex]:
    """The run's data roots by variant name: one path is the `default` variant."""
    roots = data if isinstance(data, Mapping) else {DEFAULT_DATA: data}
    return {name: DataIndex(root) for name, root in roots.items()}


def fit_waves(fits: Sequence[FitJob]) -> list[list[FitJob]]:
    """Fit jobs in waves: a fine-tuning job runs in the wave after the job that trains its start model."""
    waves: list[list[FitJob]] = []
    done: set[str] = set()
    pending = list(fits)
    targets = {f.model_dir for f in fits}
    while pending:
        wave = [f for f in pending if f.init_model is None or f.init_model not in targets or f.init_model in done]
        waves.append(wave)
        done |= {f.model_dir for f in wave}
        pending = [f for f in pending if f not in wave]
    return waves


def run_benchmark(
    protocol: Protocol,
    data: str | os.PathLike | Mapping[str, str | os.PathLike],
    out: str | os.PathLike,
    methods: Sequence[str | tuple[str, str | None, dict[str, Any]]],
    method_configs: Mapping[str, Mapping[str, Any]] | None = None,
    executor: ExecutorConfig = ExecutorConfig(),
    overwrite: bool = False,
    device: str = "cpu",
    fit_only: bool = False,
    progress: bool = False,
    models: str | os.PathLike | None = None,
    isolated: bool = True,
    sandboxed: bool = True,
) -> RunResult:
    """Run (or resume) a protocol for the method rows; see the module docstring. `data` is a data root, or
    data variants by name (`default` for cells and rows that name none). With `fit_only` only the
    training jobs run. `models` is the model store (default RUN/models). `isolated` False runs methods in
    this process (debugging only: every result says so); `sandboxed` False runs isolated workers without the
    Landlock sandbox (debugging, measurements: every result says `process-only`)."""
    files = RunFiles(Path(out).resolve())
    store = Path(models).resolve() if models else files.models
    specs = resolve_methods(list(methods), protocol, method_configs or {})
    indexes = data_indexes(data)
    plan = make_plan(protocol, specs, indexes, files, store, device, isolated, sandboxed)
    if not plan.jobs:
        raise ConfigError(f"protocol {protocol.name}: none of its test scenes is in {data} (missing: {plan.missing})")
    _check_inputs(indexes, plan)
    for lost in plan.missing:
        log.warning("protocol %s, cell %s: no %s/%s samples of split(s) %s in %s", protocol.name, lost["cell"], lost["dataset"], lost["scene"], lost["splits"], data)
    sandbox = sandbox_level(isolated, sandboxed)
    resolved = _resolved_config(protocol, specs, indexes, plan, isolated, sandbox)
    run_info = {"versions": versions(), "device": device_info(device), "landlock_abi": landlock_abi()}
    if sandboxed and sandbox == PROCESS_ONLY:
        log.warning("this kernel has no Landlock: method workers run isolated but without a file-system sandbox, and every row says so (sandbox = process-only)")
    if not fit_only:
        check_run_config(files, resolved, overwrite)
        files.root.mkdir(parents=True, exist_ok=True)
        if overwrite:
            for path in (files.results, files.summary):
                path.unlink(missing_ok=True)
            log.info("%s: removed %d stale job and model folders", files.root, remove_stale(files, plan, store))

    todo_fits = [f for f in plan.fit_jobs if not (Path(f.model_dir) / FIT_DONE).exists()]
    fits_failed: dict[str, str] = {}
    for wave in fit_waves(todo_fits):
        blocked = [f for f in wave if f.init_model in fits_failed]
        for fit in blocked:
            fits_failed[fit.model_dir] = f"its start model failed to train ({fits_failed[fit.init_model]})"
        runnable = [f for f in wave if f not in blocked]
        for outcome in _progress(map_tasks(execute_fit, runnable, executor, resources=_resources(device)), len(runnable), "training", progress):
            if not outcome.ok:
                fits_failed[outcome.item.model_dir] = f"{type(outcome.exception).__name__}: {outcome.exception}"
                log.error("training %s for cell %s failed:\n%s", outcome.item.method.label, outcome.item.cell, outcome.traceback)
    result = RunResult(files.root, pd.DataFrame(), {}, 0, 0, len(todo_fits) - len(fits_failed), len(plan.fit_jobs) - len(todo_fits), fits_failed)
    if fit_only:
        return result

    failed_jobs = {j.key: f"training failed: {fits_failed[j.model_dir]}" for j in plan.jobs if j.model_dir in fits_failed}
    for job in plan.jobs:  # their rows are method errors; a rerun retries the training
        if job.key in failed_jobs:
            files.job(job.key).mkdir(parents=True, exist_ok=True)
            write_json_atomic(files.job_spec(job.key), job.record())
    todo = list({j.key: j for j in plan.jobs if j.key not in failed_jobs and not files.predictions(j.key).exists()}.values())
    todo.sort(key=lambda j: (j.method.label, j.model_dir or "", j.prior.key))  # consecutive jobs reuse one isolated worker
    for outcome in _progress(map_tasks(execute_job, todo, executor, resources=_resources(device)), len(todo), "predicting", progress):
        outcome.result()  # a job-level error (the data changed under the run) is not a method's failure
    result.jobs_run, result.jobs_skipped = len(todo), len({j.key for j in plan.jobs}) - len(todo) - len(failed_jobs)  # levels of a prior-free method share a key
    run = {
        "run_format_version": RUN_FORMAT_VERSION,
        "protocol": resolved["protocol"],
        "methods": resolved["methods"],
        "tests": _tests(plan),
        "missing_tests": plan.missing,
        "jobs": [j.record() for j in plan.jobs],  # one per (job, prior level): levels of a prior-free method share a key
        "published": [to_mapping(r) for r in protocol.published],  # the paper's numbers, shown beside the measured ones
    }
    roots = {name: str(index.root.resolve()) for name, index in indexes.items()}
    write_json_atomic(files.config, {"resolved": resolved, "run": run, "protocol_source": protocol.source, "data": roots.get(DEFAULT_DATA, next(iter(roots.values()))), "data_roots": roots, "models": str(store), "evaluation": protocol.evaluation.to_dict(), "failed_jobs": failed_jobs, **run_info})
    result.results, result.summary = score_run(files, protocol.evaluation, executor, records=[j.record() for j in plan.jobs], failed=failed_jobs)
    return result


def _resources(device: str):
    """Ray resources of a job: a GPU for CUDA runs."""
    return (lambda job: {"num_gpus": 1}) if device.startswith("cuda") else None


def load_run_config(files: RunFiles) -> dict[str, Any]:
    """RUN/config.json, or NotFoundError naming it."""
    if not files.config.is_file():
        raise NotFoundError(f"{files.config}: no such file (not a RUN written by `i2pbench run`)")
    return json.loads(files.config.read_text())


def score_run(
    files: RunFiles,
    evaluation: EvalConfig,
    executor: ExecutorConfig = ExecutorConfig(),
    records: Sequence[dict[str, Any]] | None = None,
    failed: dict[str, str] | None = None,
    out: Path | None = None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Score a RUN's stored predictions with `evaluation` and write results.parquet and summary.json (into
    the RUN, or into `out`). Without `records` the finished jobs listed in RUN/config.json are scored."""
    config = load_run_config(files)
    failed = config.get("failed_jobs", {}) if failed is None else failed
    if records is None:
        records = config["run"]["jobs"]
        unfinished = {r["key"] for r in records if r["key"] not in failed and not files.predictions(r["key"]).is_file()}
        if unfinished:
            raise NotFoundError(f"{files.root}: {len(unfinished)} job(s) have no predictions yet (an interrupted run): finish it with `i2pbench run` first")
    results = score_jobs(records, files.root, evaluation, executor, failed)
    summary = run_summary(config["run"], results, evaluation, {"versions": config["versions"], "device": config["device"], "jobs": {"total": len(config["run"]["jobs"]), "failed_training": len(failed)}})
    target = RunFiles(out) if out is not None else files
    target.root.mkdir(parents=True, exist_ok=True)
    write_frame_atomic(target.results, results)
    write_json_atomic(target.summary, summary)
    return results, summary
