"""Loading a RUN directory written by `i2pbench run` (`i2pbench.runner`) for the report.

Read:
- `RUN/results.parquet`: one row per (method, cell, test scene, prior level, sample): evaluate's columns
  plus `method`, `cell`, `test` (the column label), `time_<stage>_s`, `prior_rotation_deg`,
  `prior_translation_m`, `prior_level` (`main` = the tables' prior, `sweep` = the prior-noise figure),
  `privileged` (the method reads the GT: the oracle);
- `RUN/summary.json`: `definitions`, `protocol` (cells, evaluation settings, expanded `tests` per cell),
  `methods` (order, `uses_ground_truth`, cell labels), `leaking`, `leak_reasons`, `warnings`;
- `RUN/config.json`: `data` (the data root, for correspondence pictures), `versions`, `evaluation` (the
  protocol's own settings, which the paper's rows are compared under) and `run.published` (the protocol's
  `[[published]]` rows: the paper's numbers);
- `RUN/jobs/<key>/predictions.parquet`: each job's stored answers (the correspondences of the pictures);
- `DATA/<dataset>/manifest.json` of the data root: the segmentation the data was made with (captions).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from i2pbench.errors import RunFormatError
from i2pbench.evaluate import RESULT_COLUMNS, EvalConfig
from i2pbench.predictions import read_predictions
from i2pbench.published import PublishedRow
from i2pbench.runfiles import RunFiles
from i2pbench.store import read_manifest

RUN_COLUMNS = ("method", "cell", "test", "prior_rotation_deg", "prior_translation_m", "prior_level", "privileged", "isolated", "inputs", "job")
REQUIRED_COLUMNS = (*RESULT_COLUMNS, *RUN_COLUMNS)
STAGE_COLUMN = re.compile(r"^time_(?P<stage>.+)_s$")
PRIOR_COLUMNS = ("prior_rotation_deg", "prior_translation_m")
# Rows where the method gave no answer (it raised, or had none): left out of runtime means, as the runner does.
UNANSWERED = ("method_error", "missing")


@dataclass
class Cell:
    """One protocol cell: its name (the TRAIN of `TRAIN→TEST` columns), its description, and the column
    label the protocol gives each test `dataset/scene` (only labels other than the bare scene name)."""

    name: str
    description: str = ""
    test_labels: dict[str, str] = field(default_factory=dict)


@dataclass
class RunData:
    """Everything a report is built from. `results` holds every prior level; `main` only the main one."""

    root: Path
    results: pd.DataFrame
    summary: dict[str, Any]
    config: dict[str, Any]
    cells: dict[str, Cell]
    methods: list[str]
    oracle_methods: set[str]
    leak_warnings: list[str]
    rgbd_methods: set[str] = field(default_factory=set)  # rows whose method reads the image's depth
    in_process_methods: set[str] = field(default_factory=set)  # rows run in the runner's process (not isolated)
    published: list[PublishedRow] = field(default_factory=list)  # the paper's numbers the protocol carries
    unconfined_methods: set[str] = field(default_factory=set)  # rows run in isolated workers without the file-system sandbox

    @property
    def main(self) -> pd.DataFrame:
        """The rows of the protocol's main prior level (what the tables show)."""
        return self.results[self.results["prior_level"] == "main"]

    @property
    def stages(self) -> list[str]:
        """Per-stage timing names in column order."""
        return [m["stage"] for c in self.results.columns if (m := STAGE_COLUMN.match(c))]

    @property
    def data_root(self) -> Path | None:
        """The data root the run scored, as config.json records it."""
        data = self.config.get("data")
        return Path(data) if data else None

    def rr_thresholds(self, cell: str) -> list[float]:
        """The RMSE thresholds of RR applied in a cell (one per dataset), from the results rows."""
        return sorted(set(self.results.loc[self.results["cell"] == cell, "rr_threshold"].astype(float)))

    def evaluation(self) -> dict[str, Any]:
        """The evaluation settings the run scored with (the protocol's `[evaluation]`)."""
        evaluation = self.summary.get("protocol", {}).get("evaluation")
        if evaluation is None:
            raise RunFormatError(f"{self.root / 'summary.json'}: no protocol.evaluation")
        return evaluation

    def eval_config(self) -> EvalConfig:
        """The evaluation settings the run scored with, as an EvalConfig."""
        return EvalConfig.from_dict(self.evaluation())

    def protocol_eval_config(self) -> EvalConfig:
        """The protocol's own evaluation settings (config.json `evaluation`), which the paper's rows are
        compared under; a re-score with other settings (`i2pbench score`) leaves them as they were."""
        stored = self.config.get("evaluation")
        return EvalConfig.from_dict(stored) if stored is not None else self.eval_config()

    def definitions(self) -> dict[str, Any]:
        """Metric definitions and thresholds as the run's summary states them."""
        return dict(self.summary.get("definitions", {}))

    @property
    def prior(self) -> dict[str, Any]:
        """The protocol's pose prior (`rotation_deg`, `translation_m`, `seed`, `sweep`)."""
        return dict(self.summary.get("protocol", {}).get("prior", {}))

    def segmentation(self) -> dict[str, list[dict[str, Any] | None]]:
        """Per tested dataset, the distinct ways its test scenes were segmented, from the data root's
        manifest: `{segmenter, options}` of the last `i2pbench segment` of a scene (options: sections
        segmenter, fusion, edges), else prepare's `segmenter` with default options; None for scenes
        without segments (or data without a manifest)."""
        out: dict[str, list[dict[str, Any] | None]] = {}
        for dataset, frame in self.main.groupby("dataset", sort=False):
            manifest = (read_manifest(self.data_root / dataset) if self.data_root is not None else None) or {}
            prepared = (manifest.get("parameters") or {}).get("segmenter")
            records = []
            for scene in pd.unique(frame["scene"]):
                record = (manifest.get("scenes", {}).get(scene) or {}).get("segmentation")
                record = record or ({"segmenter": prepared, "options": {}} if prepared else None)
                if record not in records:
                    records.append(record)
            out[dataset] = records
        return out


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise RunFormatError(f"{path}: missing (written by `i2pbench run`)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise RunFormatError(f"{path}: not valid JSON ({exc})") from None


def _cells(summary: dict[str, Any], results: pd.DataFrame) -> dict[str, Cell]:
    """Cells in protocol order with their descriptions and the expanded test labels."""
    protocol = summary.get("protocol", {})
    tests = protocol.get("tests", {})
    cells = {}
    for entry in protocol.get("cells", []):
        name = entry["name"]
        labels = {t["key"]: t["label"] for t in tests.get(name, []) if t["label"] != t["key"].split("/", 1)[1]}
        cells[name] = Cell(name, entry.get("label") or _train_text(entry.get("train", [])), labels)
    for name in pd.unique(results["cell"]):
        cells.setdefault(name, Cell(name))
    return cells


def _train_text(train: list[dict[str, Any]]) -> str:
    names = [f"{sel['dataset']}/{scene}" for sel in train for scene in sel.get("scenes", [])]
    names += [f"{sel['dataset']} (all scenes)" for sel in train if not sel.get("scenes")]
    return "trained on " + ", ".join(names) if names else "no training set"


def _leak_warnings(summary: dict[str, Any]) -> list[str]:
    """The run's own leak verdict and warnings (`i2pbench.summary.leak_report`)."""
    out = []
    if summary.get("leaking"):
        reasons = " ".join(summary.get("leak_reasons", [])) or "the run flags its protocol as leaking"
        out.append(f"WARNING, LEAKING PROTOCOL: {reasons}. These numbers do not measure registration.")
    out += [f"WARNING: {w}." for w in summary.get("warnings", [])]
    return out


def load_run(root: str | Path) -> RunData:
    """Read a RUN directory; raises RunFormatError naming a missing file or column."""
    root = Path(root)
    files = RunFiles(root)
    path = files.results
    if not path.is_file():
        raise RunFormatError(f"{path}: no results (run `i2pbench run ... --out {root}` first)")
    results = pd.read_parquet(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in results.columns]
    if missing:
        raise RunFormatError(f"{path}: missing columns {missing} (a RUN scored by an older version: `i2pbench score {root}` re-scores it)")
    summary = _read_json(files.summary)
    config = _read_json(files.config)
    listed = [m for m in summary.get("methods", {}) if m in set(results["method"])]
    methods = listed + [m for m in pd.unique(results["method"]) if m not in listed]
    oracles = set(results.loc[results["privileged"].astype(bool), "method"])
    oracles |= {m for m, entry in summary.get("methods", {}).items() if entry.get("uses_ground_truth")}
    entries = summary.get("methods", {})
    rgbd = {m for m, entry in entries.items() if "depth" in entry.get("inputs", [])}
    in_process = {m for m, entry in entries.items() if not entry.get("isolated", True) and m not in oracles}
    unconfined = {m for m, entry in entries.items() if entry.get("sandbox") == "process-only"}
    published = [PublishedRow(**row) for row in config.get("run", {}).get("published", [])]
    return RunData(root, results, summary, config, _cells(summary, results), methods, oracles, _leak_warnings(summary), rgbd, in_process, published, unconfined)


def load_correspondences(run: RunData, method: str, sample_id: str, cell: str | None = None) -> dict[str, np.ndarray] | None:
    """The correspondences a method row answered for one sample at the main prior (in `cell`, else its
    first cell): `pixels`, `points`, `scores`, `cell`, read from its job's stored predictions; None when
    it gave none."""
    rows = run.main[(run.main["method"] == method) & (run.main["sample_id"] == sample_id)]
    if cell is not None:
        rows = rows[rows["cell"] == cell]
    if rows.empty:
        return None
    row = rows.iloc[0]
    path = RunFiles(run.root).predictions(row["job"])
    if not path.is_file():
        return None
    prediction = read_predictions(path).get(sample_id)
    if prediction is None or prediction.status != "ok" or not len(prediction.pixels):
        return None
    scores = np.ones(len(prediction.pixels), np.float32) if prediction.scores is None else prediction.scores
    return {"pixels": prediction.pixels, "points": prediction.points, "scores": scores, "cell": np.array(row["cell"])}


def compared_methods(run: RunData) -> list[str]:
    """The method rows that answered some sample with correspondences, the oracle (†) last."""
    answering = set(run.main.loc[run.main["n_corr"] > 0, "method"])
    ordered = [m for m in run.methods if m in answering]
    return [m for m in ordered if m not in run.oracle_methods] + [m for m in ordered if m in run.oracle_methods]


def compared_samples(run: RunData) -> list[tuple[str, str, str]]:
    """(cell, sample id, why) of the samples the comparison figures show: the best, the median and the
    worst by the median RMSE of the non-oracle method rows that answered with correspondences (a failed
    registration counts as the worst RMSE), then the one most of them failed on (status not ok), each
    sample once."""
    methods = [m for m in compared_methods(run) if m not in run.oracle_methods] or compared_methods(run)
    rows = run.main[run.main["method"].isin(methods)]
    if rows.empty:
        return []
    rmse = rows["RMSE"].where(rows["status"] == "ok", np.inf).fillna(np.inf)
    frame = rows.assign(rmse=rmse, failed=rows["status"] != "ok").groupby(["cell", "sample_id"], sort=False).agg(rmse=("rmse", "median"), failed=("failed", "sum")).reset_index()
    finite = frame[np.isfinite(frame["rmse"])].sort_values("rmse", kind="stable")
    picks = []
    if len(finite):
        picks += [(finite.iloc[0], "best (lowest median RMSE)"), (finite.iloc[(len(finite) - 1) // 2], "median RMSE"), (finite.iloc[-1], "worst (highest median RMSE)")]
    failures = frame[frame["failed"] > 0].sort_values("failed", ascending=False, kind="stable")
    if len(failures):
        picks.append((failures.iloc[0], f"a failure ({int(failures.iloc[0]['failed'])} of {len(methods)} method rows failed)"))
    out, seen = [], set()
    for pick, why in picks:
        if pick["sample_id"] not in seen:
            seen.add(pick["sample_id"])
            out.append((str(pick["cell"]), str(pick["sample_id"]), why))
    return out
