"""What a report says besides each table's own one-line caption: the run's settings, stated once for all
tables (`settings`: the protocol, samples per method, the pose prior, the segmentation the data was made
with against the paper's FastSAM / SAM3D, the metric variant, the versions), the metric definitions as
the run's summary.json states them, and the marks."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from i2pbench.config import from_mapping
from i2pbench.errors import I2PBenchError
from i2pbench.segment import SEGMENTERS, EdgeConfig, FusionConfig

from .model import Row
from .run_data import RunData

# Metrics scored from an estimated pose; their captions also carry how the pose was estimated.
POSE_METRICS = {"RR", "RMSE", "RRE", "RTE"}
CONTEXT_DEFINITIONS = ("pose", "averaging")  # the prior is a setting (`settings`), stated there once
# 2D segmenters of the SAM family (the paper: FastSAM for images, SAM3D fusion for the map).
SAM_SEGMENTERS = {"sam", "mobile_sam"}
PAPER_SEGMENTATION = "the paper segments images with FastSAM and the map with SAM3D, i.e. SAM-segmented RGB-D frames fused into the cloud"


def settings(run: RunData) -> dict[str, str]:
    """The run's settings every table shares, by name: the report states them once."""
    n = run.main.groupby("method").size()
    out = {
        "Protocol": protocol_text(run),
        "Samples per method": ", ".join(f"{m}: {int(n[m])}" for m in run.methods if m in n) + " (main prior level).",
        "Pose prior": prior_text(run),
        "Segmentation": segmentation_text(run),
        "Metrics": variant(run),
    }
    if models := models_text(run):
        out["Models"] = models
    versions = ", ".join(f"{k} {v}" for k, v in run.config.get("versions", {}).items())
    return out | ({"Versions": versions + "."} if versions else {})


def protocol_text(run: RunData) -> str:
    """`name (its table): description`, as the run's summary.json records the protocol."""
    protocol = run.summary.get("protocol", {})
    name = protocol.get("name") or "not recorded"
    table = f" ({protocol['table']})" if protocol.get("table") else ""
    return f"{name}{table}" + (f": {protocol['description']}" if protocol.get("description") else ".")


def models_text(run: RunData) -> str:
    """The rows of learned methods (config with a `preset`) that did not run the paper's preset and
    official fidelity, with what they ran, and the rows that started from given weights, with those
    weights' provenance and whether they were fine-tuned; "" when neither is the case."""
    methods = run.config.get("resolved", {}).get("methods", {})  # RUN/config.json: each row's resolved method
    configs = {label: (methods.get(label) or {}).get("config") or {} for label in run.methods}
    off = [f"{label}: {c['preset']} preset, {c.get('fidelity', 'project')} fidelity" for label, c in configs.items()
           if "preset" in c and (c["preset"], c.get("fidelity", "project")) != ("paper", "official")]  # fmt: skip
    started = [f"{label} from {weights_text(c)}" for label, c in configs.items() if c.get("weights")]
    parts = ([f"not the paper's model setup (preset paper, official fidelity): {'; '.join(off)}."] if off else []) + ([f"Start weights: {'; '.join(started)}."] if started else [])
    return " ".join(parts)


def weights_text(config: dict[str, Any]) -> str:
    """`weights X (provenance), used as they are` or `..., fine-tuned N epochs on the cell's train split`."""
    from i2pbench.methods.matr.weights import describe_weights  # torch: only for runs with start weights

    use = "used as they are" if config.get("epochs") == 0 else f"fine-tuned {config.get('epochs')} epochs on the cell's train split"
    return f"{describe_weights(config['weights'])}, {use}"


def variant(run: RunData) -> str:
    """The metric variant the run was scored with (summary.json's `variant` definition)."""
    return str(run.definitions().get("variant", "2D3D-MATR definitions (no variant recorded in this run's summary.json)."))


def prior_text(run: RunData) -> str:
    """The pose prior of the tables (the main level)."""
    prior = run.prior
    if not prior:
        return "not recorded."
    return f"the GT pose perturbed by exactly {prior['rotation_deg']:g}° about a random axis and {prior['translation_m'] * 100:g} cm in a random direction per sample."


def segmentation_text(run: RunData) -> str:
    """How each tested dataset's segments were made (segmenter, its options, fusion and edge settings),
    and whether that is the paper's segmentation (a SAM model) or another segmenter."""
    by_dataset = run.segmentation()
    used = {r["segmenter"] for records in by_dataset.values() for r in records if r}
    if not used:
        return f"the data has none ({PAPER_SEGMENTATION})."
    parts = [f"{dataset}: " + " | ".join(_record_text(r) for r in records) for dataset, records in by_dataset.items()]
    others = sorted(used - SAM_SEGMENTERS)
    verdict = f"this data used {', '.join(others)}, not a SAM model" if others else "this data used a SAM model (not FastSAM) with SAM3D-style fusion"
    return f"{verdict} ({PAPER_SEGMENTATION}): " + "; ".join(parts) + "."


def _record_text(record: dict[str, Any] | None) -> str:
    """`slic (n_segments=48, ...), 3D fusion (max_frames=12, ...), edges (...)`, defaults filled in."""
    if record is None:
        return "no segments"
    name, options = record["segmenter"], record.get("options") or {}
    try:
        sections = {
            name: asdict(from_mapping(SEGMENTERS.get(name).Config, options.get("segmenter"), f"segmenter {name}")),
            "3D fusion": asdict(from_mapping(FusionConfig, options.get("fusion"), "fusion")),
            "edges": asdict(from_mapping(EdgeConfig, options.get("edges"), "edges")),
        }
    except I2PBenchError:  # a segmenter this install does not know: its options as recorded
        sections = {name: options}
    return ", ".join(f"{key} ({', '.join(f'{k}={v}' for k, v in values.items())})" for key, values in sections.items())


def definitions(run: RunData, metrics: tuple[str, ...]) -> dict[str, str]:
    """The definitions (with thresholds) of the shown metrics exactly as the run's summary.json states
    them, plus how poses, priors and averages were made when pose-based metrics are shown."""
    stated = run.definitions()
    shown = [*metrics, *(CONTEXT_DEFINITIONS if set(metrics) & POSE_METRICS else ())]
    found = {name: str(stated[name]) for name in shown if name in stated}
    return found or {"definitions": "not recorded in this run's summary.json"}


def marks(run: RunData, rows: list[Row]) -> tuple[list[str], list[str]]:
    """Warnings (leaking protocol) and footnotes (methods that use ground truth, read depth, ran in
    process; the paper's reported rows among `rows`, with the notes the protocol gives them)."""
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
    unconfined = [m for m in run.methods if m in run.unconfined_methods]
    if unconfined:
        notes.append(f"‡ {', '.join(unconfined)} ran in isolated workers without the file-system sandbox (no Landlock): a method that searched the disk could have read the data.")
    reported = [r for r in rows if r.reported]
    if reported:
        notes.append(
            "Italic rows marked (reported): the numbers the paper prints, from the protocol's [[published]] rows, under the protocol's own "
            "evaluation settings; never bold. A † in their names is the paper's own mark, not this suite's. "
            f"{'Δ: the measured value minus the reported one of the row whose `matches` names the method row (empty when none does, or for RR at another threshold).' if any(r.matches for r in reported) else ''}"
        )
        notes += list(dict.fromkeys(f"{r.method} (reported): {note}." for r in reported for note in [r.note] if note))
    notes.append("Bold: the best measured value of each column (higher is better for IR, IR_px, FMR, RR, FPS; lower for RTE, RRE, RMSE and times).")
    return warnings, notes
