"""Paper-style result tables of a RUN, measured rows from its summary.json beside the paper's printed rows.

Layouts (each a `model.Table` of `Block`s):
- `cross_scene_table` (Table 1): per cell and test dataset an IR and an RR block, `TRAIN→TEST` columns, AVG;
- `per_dataset_table` (Table 2): per test dataset an IR and an RR block, a column per scene, AVG;
- `pose_error_tables` (Table 4, TUM; KITTI): per test dataset a block per scene (its label as the paper
  titles it: fr1, ...) of IR, RR, RTE/m and RRE/deg, and an AVG block;
- `compact_tables` (Tables 3, 5, 6, 10): one row per method of one value per metric (Venue, IR, RR /
  RTE, RRE ...), over a dataset, a cell or every cell pooled (the supplement's mean over the
  cross-scene setting); one per compact paper table, else one pooled table;
- the ablations (Tables 7-9, 11-13) in their own layouts: `ablations.py`;
- `runtime_table`: milliseconds per stage, every stage a method times; the paper's runtime table
  (Table 14: segmentation, initialisation, MP-mining, HE-adapting, HC-pruning, All, FPS): `runtime.py`.
Values come from the RUN's summary.json (`i2pbench.summary`: scene means, dataset and pooled blocks as
the run's averaging defines them); reports never re-aggregate. Reported rows come from the protocol's
`[[published]]` rows (`reference`). Renderers (LaTeX, Markdown, CSV) only format what is here.
"""

from __future__ import annotations

import math
import re
from typing import Any

import pandas as pd

from i2pbench.published import AVG, PublishedRow

from . import captions, reference
from .labels import column_label, scene_labels
from .model import Block, Column, Row, Table
from .reference import PaperTable
from .run_data import UNANSWERED, RunData

UNITS = {"RMSE": "m", "RTE": "m", "RRE": "deg", "time": "ms"}
POSE_TABLE_METRICS = ("IR", "RR", "RTE", "RRE")
LABELS = {"edge_precision": "edge precision"}  # column titles of metrics without a unit
# Stages the runner times for every method (the method's own stages come first in the runtime table).
RUNNER_STAGES = ("predict", "pose")
STAGE_LABELS = {"predict": "predict (all)", "pose": "pose (PnP)", "transfer": "transfer"}


def row_of(run: RunData, method: str, values: list[float], rr_threshold: float | None = None) -> Row:
    """A measured row of a method row with its marks (reads the GT, reads depth, not isolated or not confined)."""
    unprotected = method in run.in_process_methods or method in run.unconfined_methods
    return Row(method, values, method in run.oracle_methods, method in run.rgbd_methods, unprotected, label=method, rr_threshold=rr_threshold)


# ---------------------------------------------------------------- the summary's blocks


class SceneStats:
    """Per (method row, cell) the blocks of the RUN's summary.json (built by `i2pbench.summary`): scene
    blocks are means over samples (RRE/RTE over registered pairs), dataset blocks means over scenes (or
    pairs, as the run's averaging says), and each method row's block pooled over every cell."""

    def __init__(self, run: RunData):
        methods = run.summary.get("methods", {})
        self.blocks = {(method, cell): block for method, entry in methods.items() for cell, block in entry["cells"].items() if block.get("overall")}
        self.pools = {method: entry["pooled"] for method, entry in methods.items() if entry.get("pooled")}

    def has(self, method: str, cell: str, dataset: str | None = None) -> bool:
        """Whether the method was scored in the cell (on the dataset)."""
        block = self.blocks.get((method, cell))
        return block is not None and (dataset is None or dataset in block["datasets"])

    def block(self, method: str, cell: str | None, dataset: str | None = None, scene: str | None = None) -> dict[str, Any]:
        """A summary block: a scene's (`dataset/scene`), a dataset's, a cell's overall, or (cell None) the
        method's pool over every cell; empty when absent."""
        if cell is None:
            return self.pools.get(method, {})
        cell_block = self.blocks.get((method, cell), {})
        if scene is not None:
            return cell_block.get("scenes", {}).get(scene, {})
        return cell_block.get("datasets", {}).get(dataset, {}) if dataset is not None else cell_block.get("overall", {})

    def scene(self, method: str, cell: str, name: str, metric: str) -> float:
        """A scene's mean (`name` = dataset/scene); NaN when absent."""
        return _number(self.block(method, cell, scene=name).get(metric))


def _number(value) -> float:
    return math.nan if value is None else float(value)


def _threshold(block: dict[str, Any]) -> float | None:
    """The RR threshold a summary block was scored at (None: absent, or several)."""
    value = block.get("rr_threshold")
    return float(value) if isinstance(value, (int, float)) else None


# ---------------------------------------------------------------- shared pieces


def _groups(run: RunData):
    """(cell, dataset, [dataset/scene, ...]) in the run's order."""
    for (cell, dataset), frame in run.main.groupby(["cell", "dataset"], sort=False):
        yield cell, dataset, [f"{dataset}/{s}" for s in pd.unique(frame["scene"])]


def _keys(run: RunData, cell: str, scenes: list[str]) -> list[str]:
    """The protocol's label of each test scene in a cell (what the paper's printed values are keyed by)."""
    given = run.cells[cell].test_labels
    return [given.get(s, s.split("/", 1)[1]) for s in scenes]


def _cross_labels(run: RunData, cell: str, scenes: list[str]) -> list[str]:
    """`TRAIN→TEST` column labels: the protocol's own labels, else the cell name and the scene's short label."""
    short = scene_labels(scenes)
    given = run.cells[cell].test_labels
    return [column_label(given[s]) if s in given else f"{cell}→{short[s]}" for s in scenes]


def _scene_only_labels(run: RunData, scenes: list[str]) -> dict[str, str]:
    """Per-dataset column labels: the protocol's labels without a `TRAIN->` part (RG-1, fr1), else short labels."""
    labels = scene_labels(scenes)
    for cell in run.cells.values():
        labels.update({s: label.split("->")[-1] for s, label in cell.test_labels.items() if s in labels})
    return labels


def _cells_note(run: RunData) -> str:
    return "Cells: " + "; ".join(f"{c.name} = {c.description}" for c in run.cells.values()) + "."


def _avg_note(run: RunData) -> str:
    if run.eval_config().averaging == "pairs":
        return "AVG: the mean over all test pairs (averaging 'pairs'), not over the scene columns"
    return "AVG: the mean over the test scenes"


def _for_dataset(run: RunData, dataset: str, metrics: tuple[str, ...]) -> tuple[str, ...]:
    """The metrics shown for a dataset: IR becomes IR_px where no sample has depth (IR is N/A there,
    e.g. KITTI), as evaluate defines IR_px for such samples."""
    rows = run.main[run.main["dataset"] == dataset]
    pixel_only = rows["IR"].isna().all() and rows["IR_px"].notna().any()
    return tuple("IR_px" if m == "IR" and pixel_only else m for m in metrics)


def _shown(run: RunData, metrics: tuple[str, ...]) -> tuple[str, ...]:
    """Every metric some dataset of the run shows (for the definitions)."""
    return tuple(dict.fromkeys(m for d in pd.unique(run.main["dataset"]) for m in _for_dataset(run, d, metrics)))


def _only_cell(run: RunData, dataset: str) -> str | None:
    """The one cell that tests a dataset (None when several do: their columns are not one paper block)."""
    cells = pd.unique(run.main.loc[run.main["dataset"] == dataset, "cell"])
    return str(cells[0]) if len(cells) == 1 else None


def _protocol_threshold(run: RunData, datasets: list[str]) -> float | None:
    """The protocol's RR threshold (metres) over the datasets, which the paper's rows are printed at (None: several)."""
    config = run.protocol_eval_config()
    values = {config.rr_threshold_for(d) for d in datasets}
    return values.pop() if len(values) == 1 else None


def _published(run: RunData, layout: str, cell: str | None, dataset: str | None) -> list[PublishedRow]:
    """The protocol's printed rows of a layout that belong to a block of `cell` and `dataset`."""
    return [r for r in reference.of_layout(run.published, layout) if reference.fits(r, cell, dataset, len(run.cells))]


def _table(run: RunData, name: str, title: str, note: str, blocks: list[Block], metrics: tuple[str, ...], papers: set[str]) -> Table:
    """A table with the common caption, marks and definitions; its title names the paper tables whose
    printed rows it shows."""
    if papers:
        title += " (with the rows " + ", ".join(sorted(papers)) + " prints)"
    rows = [r for b in blocks for r in b.rows]
    return Table(name, title, note, blocks, *captions.marks(run, rows), captions.definitions(run, metrics), captions.settings(run))


def _scene_rows(run: RunData, stats: SceneStats, cell: str, dataset: str, metric: str, scenes: list[str]) -> list[Row]:
    """One row per method scored on the dataset in the cell: its scene means and the dataset value (AVG);
    rows whose values are all N/A stay visible."""
    rows = []
    for method in run.methods:
        if stats.has(method, cell, dataset):
            values = [stats.scene(method, cell, s, metric) for s in scenes]
            block = stats.block(method, cell, dataset)
            rows.append(row_of(run, method, values + [_number(block.get(metric))], _threshold(block)))
    return rows


def _metric_block(run: RunData, corner: str, columns: list[Column], rows: list[Row], cell: str | None, dataset: str, papers: set[str]) -> Block:
    """A block of one metric over scene columns and AVG, with the printed rows that fit it (Tables 1, 2)."""
    block = Block(corner, columns, rows)
    if cell is not None:
        papers |= reference.attach(block, _published(run, "scene_blocks", cell, dataset), [len(columns) - 1], _protocol_threshold(run, [dataset]))
    return block


# ---------------------------------------------------------------- tables


def cross_scene_table(run: RunData, stats: SceneStats, metrics: tuple[str, ...] = ("IR", "RR")) -> Table:
    """Table 1 layout: per cell (and test dataset), one block per metric; a `TRAIN→TEST` column per test
    scene and AVG, with the paper's printed rows of the cell and a Δ AVG column."""
    blocks, papers = [], set()
    for cell, dataset, scenes in _groups(run):
        labels, keys = _cross_labels(run, cell, scenes), _keys(run, cell, scenes)
        for metric in _for_dataset(run, dataset, metrics):
            columns = [Column(label, metric, key) for label, key in zip(labels, keys)] + [Column("AVG", metric, AVG)]
            blocks.append(_metric_block(run, metric, columns, _scene_rows(run, stats, cell, dataset, metric, scenes), cell, dataset, papers))
    note = f"Columns TRAIN→TEST: trained on TRAIN, tested on TEST; {_avg_note(run)}. {_cells_note(run)}"
    return _table(run, "cross_scene", "Registration per training and test scene", note, blocks, _shown(run, metrics), papers)


def per_dataset_table(run: RunData, stats: SceneStats, metrics: tuple[str, ...] = ("IR", "RR")) -> Table:
    """Table 2 layout: per test dataset, one block per metric; a column per scene and AVG; one row per
    method (and per training set, when several cells test that dataset; printed rows only when one does)."""
    blocks, papers = [], set()
    groups = list(_groups(run))
    labels = _scene_only_labels(run, [s for _, _, scenes in groups for s in scenes])
    for dataset in pd.unique(run.main["dataset"]):
        mine = [(cell, scenes) for cell, d, scenes in groups if d == dataset]
        scenes = list(dict.fromkeys(s for _, group in mine for s in group))
        only = _only_cell(run, dataset)
        keys = _keys(run, only, scenes) if only is not None else [None] * len(scenes)
        for metric in _for_dataset(run, dataset, metrics):
            rows = []
            for cell, _ in mine:
                for row in _scene_rows(run, stats, cell, dataset, metric, scenes):
                    if len(mine) > 1:
                        row.method = f"{row.method} [{cell}]"
                    rows.append(row)
            columns = [Column(labels[s], metric, key) for s, key in zip(scenes, keys)] + [Column("AVG", metric, AVG)]
            blocks.append(_metric_block(run, f"{metric} ({dataset})", columns, rows, only, dataset, papers))
    names = dict.fromkeys(s for _, _, scenes in groups for s in scenes)
    legend = "; ".join(f"{labels[n]} = {n}" for n in names if labels[n] != n.split("/", 1)[1])
    note = "Columns: the test scenes of each dataset" + (f" ({legend})" if legend else "") + f"; {_avg_note(run)}."
    if len(run.cells) > 1:
        note += f" A bracket after a method names its cell. {_cells_note(run)}"
    return _table(run, "per_dataset", "Registration per dataset scene", note, blocks, _shown(run, metrics), papers)


def pose_error_tables(run: RunData, stats: SceneStats) -> list[Table]:
    """Table 4 (TUM) layout, one table per test dataset: per (cell, scene) a block of IR (IR_px without
    depth), RR, RTE/m and RRE/deg per method, titled by the scene's label (fr1, ...), and per cell an AVG
    block; the paper's printed rows of each scene and Δ columns."""
    tables = []
    multi = len(run.cells) > 1
    for dataset in pd.unique(run.main["dataset"]):
        metrics = _for_dataset(run, dataset, POSE_TABLE_METRICS)
        blocks, papers = [], set()
        threshold = _protocol_threshold(run, [dataset])
        for cell, d, scenes in _groups(run):
            if d != dataset:
                continue
            prefix = f"{cell}: " if multi else ""
            methods = [m for m in run.methods if stats.has(m, cell, dataset)]
            published = _published(run, "scene_metrics", cell, dataset)
            names = _cross_labels(run, cell, scenes) if run.cells[cell].test_labels else [s.split("/", 1)[1] for s in scenes]
            parts = [(prefix + name, key, {m: stats.block(m, cell, scene=s) for m in methods}) for s, name, key in zip(scenes, names, _keys(run, cell, scenes))]
            if len(scenes) > 1:
                parts.append((f"{prefix}{dataset} AVG", AVG, {m: stats.block(m, cell, dataset) for m in methods}))
            for corner, key, by_method in parts:
                columns = [Column(_metric_label(m), m, key) for m in metrics]
                block = Block(corner, columns, [row_of(run, m, [_number(b.get(k)) for k in metrics], _threshold(b)) for m, b in by_method.items()])
                papers |= reference.attach(block, published, list(range(len(columns))), threshold)
                blocks.append(block)
        note = f"Blocks: the test scenes of {dataset} (as the protocol labels them) and their AVG; RTE and RRE: means over registered pairs only (RR = 1), N/A where a method registered none."
        tables.append(_table(run, f"pose_errors_{_slug(dataset)}", f"Pose errors on {dataset}", note, blocks, _shown(run, POSE_TABLE_METRICS), papers))
    return tables


def compact_tables(run: RunData, stats: SceneStats) -> list[Table]:
    """Tables 3, 5, 6 and 10: one table per compact paper table the protocol carries (its metrics,
    scopes, venues), and a pooled IR/RR/RTE/RRE table (the supplement's mean over every cell; with the
    edge precision when a row predicts edges) when none of the compact tables, ablations included, is pooled. The ablations have their own layouts
    (`ablations.py`)."""
    papers = [t for t in reference.paper_tables(run.published) if t.layout == "compact"]
    tables = [_compact(run, stats, paper.rows, f"paper_{_slug(paper.label)}", f"{paper.table}, one value per method", paper) for paper in papers if not paper.ablation]
    if not any(not r.cell and not r.dataset for paper in papers for r in paper.rows):
        edges = ("edge_precision",) if "edge_precision" in run.main and run.main["edge_precision"].notna().any() else ()
        metrics = _shown(run, POSE_TABLE_METRICS + edges)
        tables.append(_compact(run, stats, [], "pooled", "Mean over every cell and test scene", None, metrics))
    return tables


def _compact(run: RunData, stats: SceneStats, published: list[PublishedRow], name: str, title: str, paper: PaperTable | None, metrics: tuple[str, ...] = ()) -> Table:
    """A compact table: a block per scope of `published` (or one pooled block), one measured row per
    method row (and cell, when several test the scope's dataset), then the printed rows."""
    metrics = metrics or tuple(dict.fromkeys(reference.suite_metric(r) for r in published))
    scopes = list(dict.fromkeys((r.cell, r.dataset) for r in published)) or [("", "")]
    blocks = [_compact_block(run, stats, cell, dataset, metrics, [r for r in published if (r.cell, r.dataset) == (cell, dataset)]) for cell, dataset in scopes]
    note = "One value per method and metric over " + "; ".join(b.corner for b in blocks) + f" ({_scope_note(run, ('', '') in scopes)})."
    if paper is not None:
        note += f" Layout of {paper.table}."
    return _table(run, name, title, note, blocks, _shown(run, metrics), set())


def _compact_block(run: RunData, stats: SceneStats, cell: str, dataset: str, metrics: tuple[str, ...], published: list[PublishedRow]) -> Block:
    """One scope of a compact table: `cell` "" = every cell (pooled when `dataset` is "" too)."""
    datasets = [dataset] if dataset else list(pd.unique(run.main["dataset"]))
    if not cell and not dataset:
        sources, corner = [(None, m, m) for m in run.methods if stats.pools.get(m)], "every cell pooled" if len(run.cells) > 1 else f"cell {next(iter(run.cells))}"
    else:
        cells = [cell] if cell else [str(c) for c in pd.unique(run.main.loc[run.main["dataset"] == dataset, "cell"])]
        sources = [(c, m, m if len(cells) == 1 else f"{m} [{c}]") for c in cells for m in run.methods if stats.has(m, c, dataset or None)]
        corner = " / ".join(filter(None, [f"cell {cell}" if cell else "", dataset]))
    columns = [Column(_metric_label(m), m, AVG) for m in metrics]
    rows = []
    for source_cell, method, shown in sources:
        block = stats.block(method, source_cell, dataset or None)
        row = row_of(run, method, [_number(block.get(m)) for m in metrics], _threshold(block))
        row.method = shown
        rows.append(row)
    found = reference.reported_rows(columns, published, _protocol_threshold(run, datasets))
    text_columns = _text_columns(metrics, rows, found)
    rule = run.eval_config().rr_definition
    for row in rows:
        row.texts = [_rr_text(row.rr_threshold, rule) if c == "RR at" else "" for c in text_columns]
    for row, printed in found:
        row.texts = [_printed_text(c, row, columns, printed, run.protocol_eval_config().rr_definition) for c in text_columns]
    block = Block(corner, columns, rows + [row for row, _ in found], text_columns)
    reference.fill_deltas(block, list(range(len(columns))))
    return block


def _text_columns(metrics: tuple[str, ...], rows: list[Row], found: list[tuple[Row, PublishedRow]]) -> list[str]:
    """Venue (when a printed row has one), RR at (when the rows' RR thresholds differ), the switches and
    settings of ablation rows."""
    out = ["Venue"] if any(p.venue for _, p in found) else []
    thresholds = {r.rr_threshold for r in rows + [r for r, _ in found]}
    if "RR" in metrics and len(thresholds) > 1:
        out.append("RR at")
    out += list(dict.fromkeys(k for _, p in found for k in p.switches))
    out += list(dict.fromkeys(k for _, p in found for k in p.settings))
    return out


def _printed_text(column: str, row: Row, columns: list[Column], printed: PublishedRow, rule: str) -> str:
    """A printed row's text cell: its venue, RR threshold (none when it prints no RR), switch (✓) or setting."""
    if column == "Venue":
        return printed.venue
    if column == "RR at":
        printed_rr = [v for v, c in zip(row.values, columns) if c.metric == "RR"]
        return _rr_text(row.rr_threshold, rule) if any(math.isfinite(v) for v in printed_rr) else ""
    if column in printed.switches:
        return "✓" if printed.switches[column] else ""
    value = printed.settings.get(column, "")
    return f"{value:g}" if isinstance(value, float) else str(value)


def _rr_text(threshold: float | None, rule: str) -> str:
    """`5 cm` (RMSE threshold), `RTE < 2 m` (rule rte_rre), or `?` when unknown or several."""
    if threshold is None:
        return "?"
    return f"RTE < {threshold:g} m" if rule == "rte_rre" else f"{threshold * 100:g} cm"


def _scope_note(run: RunData, pooled: bool) -> str:
    if run.eval_config().averaging == "pairs":
        return "means over all test pairs, averaging 'pairs'"
    return "means over the test scenes" + ("; pooled: over every cell's test scenes, i.e. all the tables' columns" if pooled else "")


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
    return _table(run, "runtime", "Runtime per stage", note, [Block("Time (ms)", columns, rows)], ("runtime_s",), set())


def _metric_label(metric: str) -> str:
    unit = UNITS.get(metric)
    return f"{metric}/{unit}" if unit else LABELS.get(metric, metric)


def _slug(text: str) -> str:
    """A file-name-safe form of a label (`tab:res_3` -> `tab_res_3`)."""
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")
