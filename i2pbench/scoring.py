"""Scoring stored predictions: the stage of a benchmark run that turns every job's predictions file into
results rows, keyed by the evaluation settings only (`score_jobs`), and the scoring of one predictions
file against a data root (`evaluate_data`, the `evaluate` command).

Nothing here calls a method. Per test scene the samples are read once and every job on that scene is
scored from its predictions (`i2pbench.evaluate.score_sample`); the poses estimated by PnP are stored per
job and PnP setting (RUN/jobs/<key>/poses-<pose key>.parquet), so a change of the RR threshold, the IR
radius or the bootstrap re-scores in seconds, and only a change of the PnP setting (or its seed) runs PnP
again. Jobs whose method could not be trained are scored as `method_error` for every sample.
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .evaluate import EvalConfig, PoseRecord, pose_of, results_frame, score_predictions, score_sample
from .executor import ExecutorConfig, map_tasks
from .geometry import is_near_identity
from .metrics import metric_scale
from .predictions import Prediction, read_predictions
from .reader import SampleReader
from .runfiles import RESULTS, SUMMARY, RunFiles
from .sandbox import IN_PROCESS, PROCESS_ONLY
from .store import write_frame_atomic, write_json_atomic
from .summary import summarize

POSE_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()), ("source", pa.string()), ("T", pa.list_(pa.float64(), 16)), ("status", pa.string()),
        ("message", pa.string()), ("n_inliers", pa.int64()), ("seconds", pa.float64()),
    ]
)  # fmt: skip


def read_poses(path: Path) -> dict[str, PoseRecord] | None:
    """Stored poses by sample id, or None when the file is absent or unreadable (they are then recomputed)."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException):
        return None
    rows = table.to_pylist()
    return {r["sample_id"]: PoseRecord(r["source"], None if r["T"] is None else np.asarray(r["T"], np.float64).reshape(4, 4), r["status"], r["message"], r["n_inliers"], r["seconds"]) for r in rows}


def write_poses(path: Path, poses: dict[str, PoseRecord]) -> None:
    """Store poses by sample id atomically."""
    rows = [
        {"sample_id": sid, "source": p.source, "T": None if p.T is None else p.T.reshape(16).tolist(), "status": p.status, "message": p.message, "n_inliers": p.n_inliers, "seconds": p.seconds}
        for sid, p in poses.items()
    ]
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(pa.Table.from_pylist(rows, schema=POSE_SCHEMA), tmp)
    os.replace(tmp, path)


def _job_columns(record: dict[str, Any]) -> dict[str, Any]:
    """The columns a job adds to each of its results rows."""
    return {
        "method": record["label"], "cell": record["cell"], "test": record["test"]["label"],
        "prior_rotation_deg": record["prior"]["rotation_deg"], "prior_translation_m": record["prior"]["translation_m"],
        "prior_level": "main" if record["main"] else "sweep", "privileged": record["privileged"], "isolated": record["isolated"],
        "sandbox": record.get("sandbox", PROCESS_ONLY if record["isolated"] else IN_PROCESS),  # runs before the sandbox: isolated workers only
        "inputs": ",".join(record["method"].get("inputs", [])), "job": record["key"],
    }  # fmt: skip


def _score_scene(task: tuple[str, list[dict[str, Any]], dict[str, Any], dict[str, str]]) -> list[dict[str, Any]]:
    """The results rows of every job on one test scene of one data root: samples read once, poses from
    the cache or PnP."""
    run_root, records, evaluation, failed = task
    data, dataset = records[0]["data"], records[0]["test"]["dataset"]
    config = EvalConfig.from_dict(evaluation)
    files = RunFiles(Path(run_root))
    ids = sorted({sid for r in records for sid in r["test"]["sample_ids"]})
    samples = {s.sample_id: s for s in SampleReader(data, datasets=[dataset], scenes=[records[0]["test"]["scene"]], sample_ids=ids)}
    pose_key = config.pose_key()
    rows = []
    for record in records:
        key = record["key"]
        if key in failed:
            predictions = {sid: Prediction(sid, np.zeros((0, 2)), np.zeros((0, 3)), status="method_error", message=failed[key]) for sid in record["test"]["sample_ids"]}
        else:
            predictions = read_predictions(files.predictions(key))
        cache_path = files.poses(key, pose_key)
        poses = (read_poses(cache_path) if key not in failed else None) or {}
        fresh = False
        columns = _job_columns(record)
        for sid in record["test"]["sample_ids"]:
            sample, prediction = samples[sid], predictions.get(sid)
            pose = poses.get(sid)
            if prediction is not None and prediction.status == "ok" and pose is None:
                pose = poses[sid] = pose_of(prediction, sample.intrinsics, config)
                fresh = True
            row = score_sample(sample, prediction, config, pose, method=record["label"])
            row["gt_near_identity"] = is_near_identity(sample.T_cam_from_cloud, translation=0.01 / metric_scale(sample))
            rows.append({**columns, **row})
        if fresh and key not in failed:
            write_poses(cache_path, poses)
    return rows


def score_jobs(records: Sequence[dict[str, Any]], run_root: Path, config: EvalConfig, executor: ExecutorConfig = ExecutorConfig(), failed: dict[str, str] | None = None) -> pd.DataFrame:
    """Results of the jobs (their job.json records, which name their data root) under `config`: one row
    per (job, sample), with the job's columns first. `failed` maps job keys to the message of a training
    failure."""
    by_scene: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        by_scene[(record["data"], record["test"]["dataset"], record["test"]["scene"])].append(record)
    tasks = [(str(run_root), group, config.to_dict(), failed or {}) for _, group in sorted(by_scene.items())]
    rows = [row for outcome in map_tasks(_score_scene, tasks, executor) for row in outcome.result()]
    frame = results_frame(rows)
    front = list(_job_columns(records[0])) if records else []
    return frame[front + [c for c in frame.columns if c not in front]]


def write_evaluation(out_dir: str | Path, results: pd.DataFrame, summary: dict[str, Any]) -> tuple[Path, Path]:
    """Write `results.parquet` and `summary.json` into `out_dir` (each atomically)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results_path, summary_path = out_dir / RESULTS, out_dir / SUMMARY
    write_frame_atomic(results_path, results)
    write_json_atomic(summary_path, summary)
    return results_path, summary_path


def evaluate_data(
    data: str | Path,
    predictions_path: str | Path,
    config: EvalConfig,
    datasets=None,
    scenes=None,
    splits=None,
    progress: bool = False,
    method: str | None = None,
) -> tuple[pd.DataFrame, dict[str, Any], list[str]]:
    """Score a predictions file (of the method row `method`, for `rr_threshold_by_method`) against the
    selected samples of a data root: (results, summary, ids of predictions that match no selected sample)."""
    predictions = read_predictions(predictions_path)
    reader = SampleReader(data, datasets=datasets, scenes=scenes, splits=splits)
    results = score_predictions(reader, predictions, config, progress=progress, method=method)
    unmatched = sorted(set(predictions) - set(results["sample_id"]))
    return results, summarize(results, config), unmatched
