"""Loading a RUN directory written by `i2pbench run` (`i2pbench.runner`) for the report.

Read:
- `RUN/results.parquet`: one row per (method, cell, test scene, prior level, sample): evaluate's columns
  plus `method`, `cell`, `test` (the column label), `time_<stage>_s`, `prior_rotation_deg`,
  `prior_translation_m`, `prior_level` (`main` = the tables' prior, `sweep` = the prior-noise figure),
  `privileged` (the method reads the GT: the oracle);
- `RUN/summary.json`: `definitions`, `protocol` (cells, evaluation settings, expanded `tests` per cell),
  `methods` (order, `uses_ground_truth`, cell labels), `leaking`, `leak_reasons`, `warnings`;
- `RUN/config.json`: `data` (the data root, for correspondence pictures) and `versions`;
- `RUN/jobs/<key>/predictions.parquet`: each job's stored answers (the correspondences of the pictures).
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
from i2pbench.predictions import read_predictions
from i2pbench.runfiles import RunFiles
from i2pbench.evaluate import RESULT_COLUMNS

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

    def definitions(self) -> dict[str, Any]:
        """Metric definitions and thresholds as the run's summary states them."""
        return dict(self.summary.get("definitions", {}))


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
    """The run's own leak verdict and warnings (`i2pbench.runner.leak_report`)."""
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
        raise RunFormatError(f"{path}: missing columns {missing}")
    summary = _read_json(files.summary)
    config = _read_json(files.config)
    listed = [m for m in summary.get("methods", {}) if m in set(results["method"])]
    methods = listed + [m for m in pd.unique(results["method"]) if m not in listed]
    oracles = set(results.loc[results["privileged"].astype(bool), "method"])
    oracles |= {m for m, entry in summary.get("methods", {}).items() if entry.get("uses_ground_truth")}
    entries = summary.get("methods", {})
    rgbd = {m for m, entry in entries.items() if "depth" in entry.get("inputs", [])}
    in_process = {m for m, entry in entries.items() if not entry.get("isolated", True) and m not in oracles}
    return RunData(root, results, summary, config, _cells(summary, results), methods, oracles, _leak_warnings(summary), rgbd, in_process)


def load_correspondences(run: RunData, method: str, sample_id: str) -> dict[str, np.ndarray] | None:
    """The correspondences a method row answered for one sample at the main prior (`pixels`, `points`,
    `scores`, `cell`), read from its job's stored predictions; None when it gave none."""
    rows = run.main[(run.main["method"] == method) & (run.main["sample_id"] == sample_id)]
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


def pictured_samples(run: RunData, per_scene: int = 2) -> list[tuple[str, str]]:
    """(method, sample_id) of the first `per_scene` samples of each test scene at the main prior that
    a method answered with correspondences."""
    out = []
    for method in run.methods:
        rows = run.main[(run.main["method"] == method) & (run.main["n_corr"] > 0)]
        for _, group in rows.groupby(["cell", "dataset", "scene"], sort=False):
            out += [(method, sid) for sid in sorted(pd.unique(group["sample_id"]))[:per_scene]]
    return out
