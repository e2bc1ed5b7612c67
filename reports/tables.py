"""Paper-style result tables built from a RUN's per-sample results.

A `Table` is a list of `Block`s (the paper stacks an IR block and an RR block per training scene); each
block has a corner label, columns (each with the metric that decides its "best" direction) and one row
per method. Averages follow 2D3D-MATR: per scene first, then the mean over scenes (the AVG column is the
mean of the scene columns); both come from the RUN's summary.json (`i2pbench.summary`), the aggregation `evaluate`
and `run` use. Renderers (LaTeX, Markdown, CSV) only format what is here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .run_data import UNANSWERED, RunData

# Direction of "better" per metric; runtime columns are lower-is-better, FPS higher.
HIGHER_IS_BETTER = {"IR": True, "IR_px": True, "FMR": True, "RR": True, "RMSE": False, "RRE": False, "RTE": False, "time": False, "FPS": True}
DECIMALS = {"IR": 3, "IR_px": 3, "FMR": 3, "RR": 3, "RMSE": 3, "RRE": 3, "RTE": 3, "time": 1, "FPS": 1}
UNITS = {"RMSE": "m", "RTE": "m", "RRE": "deg", "time": "ms"}
# Metrics scored from an estimated pose; their captions also carry how the pose was estimated.
POSE_METRICS = {"RR", "RMSE", "RRE", "RTE"}
CONTEXT_DEFINITIONS = ("pose", "prior", "averaging")
# Stages the runner times for every method (the method's own stages come first in the runtime table).
RUNNER_STAGES = ("predict", "pose")
STAGE_LABELS = {"predict": "predict (all)", "pose": "pose (PnP)", "transfer": "transfer"}

# Short names of the 7-Scenes scenes as the paper writes them (C -> F = trained on Chess, tested on Fire).
SEVEN_SCENES_LETTERS = {"chess": "C", "fire": "F", "heads": "H", "office": "O", "pumpkin": "P", "redkitchen": "K", "kitchen": "K", "stairs": "S"}
# Dataset prefixes of the cross-dataset table (RG-1 = the first RGB-D Scenes v2 test scene).
DATASET_PREFIX = {"rgbdv2": "RG", "scannet": "SC", "selfcollected": "SE", "self-collected": "SE", "tum": "fr"}


@dataclass
class Column:
    """A table column: its header label and the metric that decides its best value."""

    label: str
    metric: str

    @property
    def higher_is_better(self) -> bool:
        return HIGHER_IS_BETTER[self.metric]

    @property
    def decimals(self) -> int:
        return DECIMALS[self.metric]


@dataclass
class Row:
    """One method row's values across a block's columns (NaN = no value), with what sets it apart: it
    reads the GT (`oracle`, never bold), reads the image's depth (`rgbd`, never bold against image-only
    rows) or ran in the runner's process (`in_process`, marked)."""

    method: str
    values: list[float]
    oracle: bool = False
    rgbd: bool = False
    in_process: bool = False

    @property
    def marks(self) -> str:
        """The marks after the row's name: † reads the GT, (RGB-D) reads depth, ‡ not isolated."""
        return ("†" if self.oracle else "") + (" (RGB-D)" if self.rgbd else "") + ("‡" if self.in_process else "")


@dataclass
class Block:
    """A header line (corner label + column labels) and the method rows beneath it."""

    corner: str
    columns: list[Column]
    rows: list[Row]

    def best(self) -> list[set[int]]:
        """Per column, the indices of the rows holding the true best value at the displayed precision;
        rows of methods that use ground truth (oracle) never count, RGB-D rows only compete when no
        image-only row does, and a column with fewer than two competing values has no best."""
        out = []
        image_only = any(not row.oracle and not row.rgbd for row in self.rows)
        for c, column in enumerate(self.columns):
            candidates = {r: round(row.values[c], column.decimals) for r, row in enumerate(self.rows) if not row.oracle and not (image_only and row.rgbd) and np.isfinite(row.values[c])}
            if len(candidates) < 2:  # a best needs a comparison: a lone competitor is not bold
                out.append(set())
                continue
            target = (max if column.higher_is_better else min)(candidates.values())
            out.append({r for r, v in candidates.items() if v == target})
        return out


@dataclass
class Table:
    """A titled table with a caption, the definitions of its metrics, footnotes and any warnings (every
    rendering shows all of them)."""

    name: str
    title: str
    caption: str
    blocks: list[Block]
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    definitions: dict[str, str] = field(default_factory=dict)  # metric -> definition, from summary.json

    def to_frame(self) -> pd.DataFrame:
        """Long form: one row per (block, method, column) with the value and whether it is the best."""
        records = []
        for b, block in enumerate(self.blocks):
            best = block.best()
            for r, row in enumerate(block.rows):
                for c, column in enumerate(block.columns):
                    records.append(
                        {
                            "table": self.name,
                            "block": block.corner,
                            "block_index": b,
                            "method": row.method,
                            "uses_ground_truth": row.oracle,
                            "column": column.label,
                            "metric": column.metric,
                            "value": row.values[c],
                            "best": r in best[c],
                        }
                    )
        return pd.DataFrame.from_records(records)


def row_of(run: RunData, method: str, values: list[float]) -> Row:
    """A table row of a method row with its marks (reads the GT, reads depth, not isolated)."""
    return Row(method, values, method in run.oracle_methods, method in run.rgbd_methods, method in run.in_process_methods)


def format_value(value: float, column: Column) -> str:
    """The displayed text of a value (N/A when missing)."""
    return "N/A" if not np.isfinite(value) else f"{value:.{column.decimals}f}"


# ---------------------------------------------------------------- labels


def scene_labels(names: list[str]) -> dict[str, str]:
    """Short labels of `dataset/scene` names: 7-Scenes letters, RG-1 style prefixes for numbered scenes
    of known datasets, else unique initials, else the scene names themselves."""
    labels: dict[str, str] = {}
    by_dataset: dict[str, list[str]] = {}
    for name in dict.fromkeys(names):
        dataset, _, scene = name.rpartition("/")
        by_dataset.setdefault(dataset, []).append(scene)
    for dataset, scenes in by_dataset.items():
        labels.update({f"{dataset}/{s}" if dataset else s: label for s, label in _dataset_labels(dataset, scenes).items()})
    return labels


def _dataset_labels(dataset: str, scenes: list[str]) -> dict[str, str]:
    if all(s.lower() in SEVEN_SCENES_LETTERS for s in scenes):
        return {s: SEVEN_SCENES_LETTERS[s.lower()] for s in scenes}
    prefix = DATASET_PREFIX.get(dataset.lower())
    digits = {s: "".join(ch for ch in s if ch.isdigit()) for s in scenes}
    if prefix and all(digits.values()) and len(set(digits.values())) == len(scenes):
        return {s: f"{prefix}-{int(d)}" if prefix != "fr" else f"fr{int(d)}" for s, d in digits.items()}
    initials = {s: s[:1].upper() for s in scenes}
    if len(set(initials.values())) == len(scenes):
        return initials
    return {s: s for s in scenes}


# ---------------------------------------------------------------- aggregation


class SceneStats:
    """Per (method row, cell) the blocks of the RUN's summary.json (built by `i2pbench.summary`): scene
    blocks are means over samples (RRE/RTE over registered pairs), dataset blocks means over scenes."""

    def __init__(self, run: RunData):
        self.blocks = {(method, cell): block for method, entry in run.summary.get("methods", {}).items() for cell, block in entry["cells"].items() if block.get("overall")}

    def has(self, method: str, cell: str, dataset: str | None = None) -> bool:
        """Whether the method was scored in the cell (on the dataset)."""
        block = self.blocks.get((method, cell))
        return block is not None and (dataset is None or dataset in block["datasets"])

    def scene(self, method: str, cell: str, name: str, metric: str) -> float:
        """A scene's mean (`name` = dataset/scene); NaN when absent."""
        block = self.blocks.get((method, cell), {}).get("scenes", {}).get(name, {})
        return _number(block.get(metric))

    def dataset(self, method: str, cell: str, dataset: str, metric: str) -> float:
        """A dataset's mean over its scenes; NaN when absent."""
        block = self.blocks.get((method, cell), {}).get("datasets", {}).get(dataset, {})
        return _number(block.get(metric))


def _number(value) -> float:
    return math.nan if value is None else float(value)


def _rows(run: RunData, stats: SceneStats, cell: str, dataset: str, metric: str, scenes: list[str]) -> list[Row]:
    """One row per method scored on the dataset in the cell: its scene means and their AVG (the mean
    over scenes, as evaluate defines it); rows whose values are all N/A stay visible."""
    rows = []
    for method in run.methods:
        if stats.has(method, cell, dataset):
            values = [stats.scene(method, cell, s, metric) for s in scenes]
            rows.append(row_of(run, method, values + [stats.dataset(method, cell, dataset, metric)]))
    return rows


def _groups(run: RunData):
    """(cell, dataset, [dataset/scene, ...]) in the run's order."""
    for (cell, dataset), frame in run.main.groupby(["cell", "dataset"], sort=False):
        yield cell, dataset, [f"{dataset}/{s}" for s in pd.unique(frame["scene"])]


def _column_label(text: str) -> str:
    """A protocol label as shown: `C->F` with a real arrow."""
    return text.replace("->", "→")


def _cross_labels(run: RunData, cell: str, scenes: list[str]) -> list[str]:
    """`TRAIN→TEST` column labels: the protocol's own labels, else the cell name and the scene's short label."""
    short = scene_labels(scenes)
    given = run.cells[cell].test_labels
    return [_column_label(given[s]) if s in given else f"{cell}→{short[s]}" for s in scenes]


def _scene_only_labels(run: RunData, scenes: list[str]) -> dict[str, str]:
    """Per-dataset column labels: the protocol's labels without a `TRAIN->` part (RG-1, fr1), else short labels."""
    labels = scene_labels(scenes)
    for cell in run.cells.values():
        labels.update({s: label.split("->")[-1] for s, label in cell.test_labels.items() if s in labels})
    return labels


def _cells_note(run: RunData) -> str:
    return "Cells: " + "; ".join(f"{c.name} = {c.description}" for c in run.cells.values()) + "."


def _for_dataset(run: RunData, dataset: str, metrics: tuple[str, ...]) -> tuple[str, ...]:
    """The metrics shown for a dataset: IR becomes IR_px where no sample has depth (IR is N/A there,
    e.g. KITTI), as evaluate defines IR_px for such samples."""
    rows = run.main[run.main["dataset"] == dataset]
    pixel_only = rows["IR"].isna().all() and rows["IR_px"].notna().any()
    return tuple("IR_px" if m == "IR" and pixel_only else m for m in metrics)


def _shown(run: RunData, metrics: tuple[str, ...]) -> tuple[str, ...]:
    """Every metric some dataset of the run shows (for the definitions)."""
    return tuple(dict.fromkeys(m for d in pd.unique(run.main["dataset"]) for m in _for_dataset(run, d, metrics)))


# ---------------------------------------------------------------- tables


def cross_scene_table(run: RunData, stats: SceneStats, metrics: tuple[str, ...] = ("IR", "RR")) -> Table:
    """Table 1 layout: per cell (and test dataset), one block per metric; a `TRAIN→TEST` column per test
    scene and AVG (the mean over the test scenes)."""
    blocks = []
    for cell, dataset, scenes in _groups(run):
        labels = _cross_labels(run, cell, scenes)
        for metric in _for_dataset(run, dataset, metrics):
            columns = [Column(label, metric) for label in labels] + [Column("AVG", metric)]
            blocks.append(Block(metric, columns, _rows(run, stats, cell, dataset, metric, scenes)))
    note = f"Columns TRAIN→TEST: trained on TRAIN, tested on TEST; AVG: mean over the test scenes. {_cells_note(run)}"
    return Table("cross_scene", "Registration per training and test scene", _caption(run, note), blocks, *_marks(run), _definitions(run, _shown(run, metrics)))


def per_dataset_table(run: RunData, stats: SceneStats, metrics: tuple[str, ...] = ("IR", "RR")) -> Table:
    """Table 2 layout: per test dataset, one block per metric; a column per scene and AVG; one row per
    method (and per training set, when several cells test that dataset)."""
    blocks = []
    datasets = list(pd.unique(run.main["dataset"]))
    groups = list(_groups(run))
    labels = _scene_only_labels(run, [s for _, _, scenes in groups for s in scenes])
    for dataset in datasets:
        mine = [(cell, scenes) for cell, d, scenes in groups if d == dataset]
        scenes = list(dict.fromkeys(s for _, group in mine for s in group))
        for metric in _for_dataset(run, dataset, metrics):
            rows = []
            for cell, _ in mine:
                for row in _rows(run, stats, cell, dataset, metric, scenes):
                    if len(mine) > 1:
                        row.method = f"{row.method} [{cell}]"
                    rows.append(row)
            columns = [Column(labels[s], metric) for s in scenes] + [Column("AVG", metric)]
            blocks.append(Block(f"{metric} ({dataset})", columns, rows))
    names = dict.fromkeys(s for _, _, scenes in groups for s in scenes)
    legend = "; ".join(f"{labels[n]} = {n}" for n in names if labels[n] != n.split("/", 1)[1])
    note = "Columns: the test scenes of each dataset" + (f" ({legend})" if legend else "") + "; AVG: mean over them."
    if len(run.cells) > 1:
        note += f" A bracket after a method names its cell. {_cells_note(run)}"
    return Table("per_dataset", "Registration per dataset scene", _caption(run, note), blocks, *_marks(run), _definitions(run, _shown(run, metrics)))


def pose_error_table(run: RunData, stats: SceneStats) -> Table:
    """TUM/KITTI layout: per (cell, scene) a block of IR (IR_px without depth), RR, RTE/m and RRE/deg per
    method, and per (cell, dataset) an AVG block (means over its scenes)."""
    blocks = []
    for cell, dataset, scenes in _groups(run):
        metrics = _for_dataset(run, dataset, ("IR", "RR", "RTE", "RRE"))
        columns = [Column(_metric_label(m), m) for m in metrics]
        prefix = f"{cell}: " if len(run.cells) > 1 else ""
        methods = [m for m in run.methods if stats.has(m, cell, dataset)]
        for scene in scenes:
            rows = [row_of(run, m, [stats.scene(m, cell, scene, k) for k in metrics]) for m in methods]
            blocks.append(Block(prefix + scene, columns, rows))
        if len(scenes) > 1:
            rows = [row_of(run, m, [stats.dataset(m, cell, dataset, k) for k in metrics]) for m in methods]
            blocks.append(Block(f"{prefix}{dataset} AVG", columns, rows))
    note = "RTE and RRE: means over registered pairs only (RR = 1), N/A where a method registered none."
    return Table("pose_errors", "Pose errors per scene", _caption(run, note), blocks, *_marks(run), _definitions(run, _shown(run, ("IR", "RR", "RTE", "RRE"))))


def runtime_table(run: RunData) -> Table:
    """The paper's runtime table: mean milliseconds of each of the method's own stages, of its whole
    `predict`, of the runner's PnP (`pose`), of everything (`All` = runtime_s), and FPS."""
    answered = run.main[~run.main["status"].isin(UNANSWERED)]
    warm_up = answered["time_warmup_s"].notna() if "time_warmup_s" in answered else pd.Series(False, index=answered.index)
    results = answered[~warm_up]
    own = [s for s in run.stages if s not in (*RUNNER_STAGES, "warmup")]
    stages = own + [s for s in RUNNER_STAGES if s in run.stages]
    columns = [Column(STAGE_LABELS.get(s, s), "time") for s in stages] + [Column("All", "time"), Column("FPS", "FPS"), Column("first call", "time")]
    rows = []
    for method in run.methods:
        frame = results[results["method"] == method]
        values = [float(frame[f"time_{s}_s"].mean() * 1000) for s in stages]
        total = float(frame["runtime_s"].mean())
        first = answered.loc[warm_up & (answered["method"] == method), "time_warmup_s"] if warm_up.any() else pd.Series(dtype=float)
        values += [total * 1000, 1.0 / total if total > 0 else math.nan, float(first.mean() * 1000) if len(first) else math.nan]
        rows.append(row_of(run, method, values))
    device = run.config.get("device", {})
    note = (
        f"Mean wall time per answered sample (ms) at the main prior, {len(results)} (method, sample) pairs, on "
        f"{device.get('device', 'an unrecorded device')} ({device.get('name', '?')}); N/A: a stage the method does not have. "
        "predict (all): the method's whole predict call, its stages included; transfer: handing the view to the "
        "isolated worker and the answer back; pose (PnP): the scorer's pose estimation from the correspondences; "
        "All = predict + pose; FPS = 1000 / All. The first call of each worker (loading, warm-up) is timed apart "
        "(first call) and left out of the other columns."
    )
    return Table("runtime", "Runtime per stage", note + _environment(run), [Block("Time (ms)", columns, rows)], *_marks(run), _definitions(run, ("runtime_s",)))


def all_tables(run: RunData) -> list[Table]:
    """Every table a report writes, in the paper's order."""
    stats = SceneStats(run)
    return [cross_scene_table(run, stats), per_dataset_table(run, stats), pose_error_table(run, stats), runtime_table(run)]


# ---------------------------------------------------------------- captions


def _metric_label(metric: str) -> str:
    unit = UNITS.get(metric)
    return f"{metric}/{unit}" if unit else metric


def _caption(run: RunData, note: str) -> str:
    """The table's own note and how many samples each method was scored on (main prior)."""
    n = run.main.groupby("method").size()
    counts = ", ".join(f"{m}: {int(n[m])}" for m in run.methods if m in n)
    return f"{note} Samples per method: {counts}."


def _definitions(run: RunData, metrics: tuple[str, ...]) -> dict[str, str]:
    """The definitions (with thresholds) of the shown metrics exactly as the run's summary.json states
    them, plus how poses, priors and averages were made when pose-based metrics are shown."""
    definitions = run.definitions()
    shown = [*metrics, *(CONTEXT_DEFINITIONS if set(metrics) & POSE_METRICS else ())]
    found = {name: str(definitions[name]) for name in shown if name in definitions}
    return found or {"definitions": "not recorded in this run's summary.json"}


def _environment(run: RunData) -> str:
    versions = run.config.get("versions", {})
    text = ", ".join(f"{k} {v}" for k, v in versions.items())
    return f" Versions: {text}." if text else ""


def _marks(run: RunData) -> tuple[list[str], list[str]]:
    """Warnings (leaking protocol) and footnotes (methods that use ground truth)."""
    warnings = list(run.leak_warnings)
    notes = []
    oracles = [m for m in run.methods if m in run.oracle_methods]
    if oracles:
        notes.append(f"† {', '.join(oracles)} uses the ground truth (an upper bound and metric check, not a method); it is never bold.")
    rgbd = [m for m in run.methods if m in run.rgbd_methods]
    if rgbd:
        notes.append(f"(RGB-D): {', '.join(rgbd)} also reads the image's depth map, which image-to-point-cloud methods do not get; never bold against image-only rows.")
    in_process = [m for m in run.methods if m in run.in_process_methods]
    if in_process:
        notes.append(f"‡ {', '.join(in_process)} ran in the runner's process (debugging), not isolated: it could reach the ground truth.")
    notes.append("Bold: the best value of each column (higher is better for IR, IR_px, FMR, RR, FPS; lower for RTE, RRE, RMSE and times).")
    return warnings, notes
