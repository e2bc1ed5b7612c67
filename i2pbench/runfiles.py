"""The files of a RUN directory, named in one place (the runner writes them, `score` and `report` read them).

RUN/
  config.json                      what was run: the resolved protocol, methods, data fingerprint, versions
  results.parquet                  one scored row per (method row, cell, test scene, prior level, sample)
  summary.json                     per method row and cell: metrics, intervals, runtimes, failures, definitions
  jobs/<job key>/job.json          one prediction job: method row, cell, test scene, prior level
  jobs/<job key>/predictions.parquet   its raw output: the predictions-file format, with timings and statuses
  jobs/<job key>/poses-<pose key>.parquet  poses estimated from those predictions with one PnP setting
  models/<method>/<model key>/     trained models (the default model store; `--models DIR` moves it)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

CONFIG, RESULTS, SUMMARY = "config.json", "results.parquet", "summary.json"
JOB_SPEC, PREDICTIONS = "job.json", "predictions.parquet"


@dataclass(frozen=True)
class RunFiles:
    """Paths inside one RUN directory."""

    root: Path

    @property
    def config(self) -> Path:
        return self.root / CONFIG

    @property
    def results(self) -> Path:
        return self.root / RESULTS

    @property
    def summary(self) -> Path:
        return self.root / SUMMARY

    @property
    def jobs(self) -> Path:
        return self.root / "jobs"

    @property
    def models(self) -> Path:
        return self.root / "models"

    def job(self, key: str) -> Path:
        return self.jobs / key

    def job_spec(self, key: str) -> Path:
        return self.job(key) / JOB_SPEC

    def predictions(self, key: str) -> Path:
        return self.job(key) / PREDICTIONS

    def poses(self, key: str, pose_key: str) -> Path:
        return self.job(key) / f"poses-{pose_key}.parquet"
