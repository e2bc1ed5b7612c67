"""The paper's runtime table (Table 14, tab:ab_4) in its layout: per method row, the mean milliseconds of
segmentation, initialisation, MP-mining, HE-adapting and HC-pruning, their sum (All) and FPS, with the
device named, beside the printed row (GTX 3080) and the printed FPS of the text.

Stages are the method's own timings: `segmentation` (the query image's 2D segmentation at predict
time), `mp_mining`, `he_adapting`, `hc_pruning`; initialisation is every other stage the method times
(preprocessing, backbones, MATR's coarse and fine matching: the paper's "graph initialisation,
including feature extraction"). All = the sum of the method's stages (the runner's PnP and transfer are
not in it, as the paper's All is the sum of its five columns); FPS = 1000 / All. Rows of methods that
time no stage are left out (the generic runtime table has them).
"""

from __future__ import annotations

import math

import pandas as pd

from i2pbench.published import PublishedRow

from .model import Block, Column, Row, Table
from .run_data import UNANSWERED, RunData
from .tables import RUNNER_STAGES, _table, row_of

GRAPH_STAGES = {"segmentation": "SAM", "mp_mining": "MP-mining", "he_adapting": "HE-adapting", "hc_pruning": "HC-pruning"}
INIT_KEY = "Ini."
COLUMNS = [("Segmentation", "SAM"), ("Initialisation", INIT_KEY), ("MP-mining", "MP-mining"), ("HE-adapting", "HE-adapting"), ("HC-pruning", "HC-pruning"), ("All", "All")]


def _published(run: RunData) -> list[PublishedRow]:
    """The protocol's printed runtimes of whole pipelines (time rows with an All column, FPS rows)."""
    return [r for r in run.published if r.metric in ("time_ms", "FPS") and "All" in r.values and not r.settings]


def _reported(rows: list[PublishedRow]) -> list[Row]:
    """One reported row per printed method: its stage times and FPS merged, its device as text."""
    out = []
    for method in dict.fromkeys(r.method for r in rows):
        mine = [r for r in rows if r.method == method]
        times = next((r.values for r in mine if r.metric == "time_ms"), {})
        fps = next((r.values["All"] for r in mine if r.metric == "FPS"), math.nan)
        values = [times.get(key, math.nan) for _, key in COLUMNS] + [fps]
        device = next((r.device for r in mine if r.device), "not stated")
        note = "; ".join(dict.fromkeys(r.note for r in mine if r.note))
        out.append(Row(method, values, reported=True, matches=next((r.matches for r in mine if r.matches), ""), note=note, texts=[device]))
    return out


def paper_runtime_table(run: RunData) -> list[Table]:
    """The runtime table in the paper's layout (module docstring); none when the protocol prints no
    runtime and no method row times a graph stage."""
    printed = _published(run)
    own = [s for s in run.stages if s not in (*RUNNER_STAGES, "warmup", "transfer")]
    if not printed and not set(GRAPH_STAGES) & set(own):
        return []
    answered = run.main[~run.main["status"].isin(UNANSWERED)]
    if "time_warmup_s" in answered:
        answered = answered[answered["time_warmup_s"].isna()]
    device = run.config.get("device", {})
    device_text = f"{device.get('device', '?')} ({device.get('name', '?')})"
    columns = [Column(label, "time", key) for label, key in COLUMNS] + [Column("FPS", "FPS", "All")]
    rows = []
    for method in run.methods:
        frame = answered[answered["method"] == method]
        times = frame[[f"time_{s}_s" for s in own]] * 1000 if own else pd.DataFrame(index=frame.index)
        timed = times.notna().any(axis=1)
        if not timed.any():
            continue
        times = times[timed]
        init = [f"time_{s}_s" for s in own if s not in GRAPH_STAGES]
        stage = {key: times[f"time_{s}_s"].mean() if f"time_{s}_s" in times and times[f"time_{s}_s"].notna().any() else math.nan for s, key in GRAPH_STAGES.items()}
        stage[INIT_KEY] = times[init].sum(axis=1, min_count=1).mean() if init else math.nan
        total = float(times.sum(axis=1).mean())
        row = row_of(run, method, [float(stage[key]) for _, key in COLUMNS[:-1]] + [total, 1000.0 / total if total > 0 else math.nan])
        row.texts = [device_text]
        rows.append(row)
    block = Block("Time (ms)", columns, rows + _reported(printed), ["Device"])
    note = (
        f"Mean milliseconds per answered sample at the main prior, first call of each worker left out, on {device_text}. "
        "Segmentation: the query image's 2D segmentation at predict time (the paper: FastSAM); Initialisation: every other "
        "stage the method times (preprocessing, backbones, coarse and fine matching; the paper: graph initialisation with "
        "feature extraction); All: the sum of the method's stages (without the runner's PnP, as the paper's All is the sum "
        "of its columns); FPS = 1000 / All; N/A: a stage the method does not have. Devices differ between the measured and "
        "the printed rows: no Δ column."
    )
    return [_table(run, "paper_tab_ab_4", "Runtime per stage in the paper's layout (Table 14, tab:ab_4)", note, [block], ("runtime_s",), set())]
