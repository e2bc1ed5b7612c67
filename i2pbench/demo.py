"""`i2pbench demo`: the whole suite on synthetic data in a few minutes on a laptop CPU.

Stages, each under OUT/ and each reused by a rerun when its inputs did not change:
1. `raw`: synthetic 7-Scenes-layout scenes (`i2pbench.synth.synthesize`);
2. `data`: `prepare 7scenes` (2D3D-MATR fragments), with 2D/3D segments and GT edges (`--segmenter`);
3. `run`: the `demo` protocol (perturbed pose prior, RR at the protocol's threshold, a prior-noise sweep)
   for the chosen methods (`i2pbench.runner.run_benchmark`; finished jobs are skipped);
4. `report`: the paper-style tables and the figures (`i2pbench.reports.build.write_report`).
OUT/demo.json records the settings each stage was made with, so a changed setting redoes that stage
and the ones after it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

STAMP = "demo.json"
DEFAULT_METHODS = ("identity-prior", "oracle", "render-match", "matr", "hgi2p", "hgi2p-noprune")
# `--train-from-scratch`: the learned methods train their tiny presets on the demo's train split from a
# fresh initialisation (the demo's path before shipped weights), instead of starting from `synth-small`.
FROM_SCRATCH = {"preset": "tiny", "weights": "", "epochs": 20, "lr": 1e-3, "val_fraction": 0.1}  # the tiny presets' own lr and hold-out
LEARNED = ("matr", "hgi2p")


@dataclass(frozen=True)
class DemoConfig:
    """Settings of a demo run (`segmenter` None = no segments)."""

    scenes: int = 2
    frames: int = 24  # per synthetic sequence (each scene has a train and a test sequence)
    seed: int = 0
    fragment_frames: int = 12
    stride: int = 2  # 6 images per 12-frame fragment: anchor images (identity GT) stay under 25 %
    segmenter: str | None = "slic"
    methods: tuple[str, ...] = DEFAULT_METHODS
    max_samples: int | None = None  # per test scene (None = all)
    workers: int = 1
    train_from_scratch: bool = False  # learned methods from a fresh initialisation, not the shipped weights

    def __post_init__(self) -> None:
        if self.scenes < 1 or self.frames < 2:
            raise ValueError(f"the demo needs at least 1 scene and 2 frames, got {self.scenes} and {self.frames}")
        if self.fragment_frames > self.frames:
            raise ValueError(f"fragment_frames ({self.fragment_frames}) must not exceed frames ({self.frames})")
        if not self.methods:
            raise ValueError("the demo needs at least one method")

    def stage_settings(self, segmenter: str | None) -> dict[str, dict[str, Any]]:
        """What each stage depends on (a stage is redone when its settings, or an earlier stage's, change)."""
        return {
            "raw": {"layout": "7scenes", "scenes": self.scenes, "frames": self.frames, "seed": self.seed},
            "data": {"fragment_frames": self.fragment_frames, "stride": self.stride, "segmenter": segmenter},
            "run": {"protocol": "demo", "methods": list(self.methods), "max_samples": self.max_samples, "train_from_scratch": self.train_from_scratch},
        }


@dataclass
class DemoResult:
    """Where the demo wrote everything, what it reused, and how long each stage took."""

    out: Path
    report: Path
    tables: list[Path] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    segmenter: str | None = None


def checked_segmenter(name: str | None) -> str | None:
    """`name` when it names a known segmenter (PluginError listing them otherwise); None = no segments."""
    if name is not None:
        from .segment import SEGMENTERS

        SEGMENTERS.get(name)
    return name


def _read_stamp(out: Path) -> dict[str, Any]:
    path = out / STAMP
    return json.loads(path.read_text()) if path.is_file() else {}


def _write_stamp(out: Path, stamp: dict[str, Any]) -> None:
    from .store import write_json_atomic

    write_json_atomic(out / STAMP, stamp)


def run_demo(out: str | Path = "runs/demo", config: DemoConfig | None = None, echo: Callable[[str], None] = print, progress: bool = True) -> DemoResult:
    """Run (or resume) the demo under `out`; see the module docstring."""
    from .convert import CONVERTERS, PrepareConfig
    from .convert.pipeline import prepare
    from .executor import ExecutorConfig
    from .segment import annotator_factory
    from .protocol import load_protocol
    from .reports.build import write_report
    from .runner import run_benchmark
    from .synth import synthesize

    config = config or DemoConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    segmenter = checked_segmenter(config.segmenter)
    executor = ExecutorConfig("process" if config.workers > 1 else "local", config.workers)
    settings = config.stage_settings(segmenter)
    stamp = _read_stamp(out)
    result = DemoResult(out, out / "report", segmenter=segmenter)
    raw, data, run_dir = out / "raw", out / "data", out / "run"

    def make_raw() -> bool:
        summary = synthesize(raw, "7scenes", config.scenes, config.frames, config.seed, overwrite=True)
        echo(f"      {summary.files} files for scenes {', '.join(summary.scenes)} in {summary.seconds:.1f} s")
        return True

    def make_data() -> bool:
        # Data finished earlier with other settings, or made from raw data that was just redone: replace
        # it. An interrupted data stage (no stamp yet) on unchanged raw data resumes scene by scene.
        replace_data = "data" in stamp or redo_rest
        prepare_config = PrepareConfig(fragment_frames=config.fragment_frames, stride=config.stride, segmenter=segmenter)
        summary = prepare(CONVERTERS.get("7scenes")(raw), data, prepare_config, overwrite=replace_data, progress=progress, executor=executor, annotator=annotator_factory(segmenter))
        skipped = sum(summary.skipped_total().values())
        echo(f"      {summary.n_samples} samples written, {skipped} frames skipped" + ("" if segmenter else " (no segments)"))
        return True

    def make_run() -> bool:
        protocol = load_protocol("demo").with_options(max_per_scene=config.max_samples)
        if config.train_from_scratch:
            methods = {name: {**table, **FROM_SCRATCH} if name in LEARNED else table for name, table in protocol.methods.items()}
            protocol = replace(protocol, methods=methods)
        # overwrite: a changed method list or data replaces the stale jobs; jobs with unchanged hashes are kept.
        outcome = run_benchmark(protocol, data, run_dir, list(config.methods), executor=executor, overwrite=True, progress=progress)
        echo(f"      {outcome.jobs_run} jobs run, {outcome.jobs_skipped} reused; {len(outcome.results)} scored (method, sample, prior level) rows")
        return outcome.jobs_run + outcome.fits_run > 0 or stamp.get("run") != settings["run"]

    def make_report() -> bool:
        files = write_report(run_dir, result.report)
        result.tables = [p for paths in files.tables.values() for p in paths] + files.documents
        result.figures = files.figures
        return True

    stages = [
        ("raw", (raw / "synth.json").is_file(), make_raw, f"{config.scenes} synthetic 7-Scenes-layout scenes x {config.frames} frames a sequence -> {raw}"),
        ("data", (data / "7scenes" / "manifest.json").is_file(), make_data, f"prepare 7scenes (fragments of {config.fragment_frames} frames, stride {config.stride}, segmenter {segmenter}) -> {data}"),
        # The runner itself skips finished jobs by their config hash (method and its config, evaluation
        # settings, prior, sample ids, data files), so the run stage always asks it (~1 s when all is done).
        ("run", False, make_run, f"protocol demo with {', '.join(config.methods)} -> {run_dir}"),
        ("report", False, make_report, f"tables and figures -> {result.report}"),  # cheap: always redrawn
    ]
    redo_rest = False  # once a stage did work, every later stage is redone too
    for k, (name, done, action, what) in enumerate(stages, 1):
        start = time.perf_counter()
        redo = redo_rest or not done or stamp.get(name) != settings.get(name)
        echo(f"[{k}/{len(stages)}] {name}: {what}" + ("" if redo else " (already done, reused)"))
        if redo and action():
            redo_rest = True
            stamp[name] = settings.get(name)
            _write_stamp(out, stamp)
        else:
            result.reused.append(name)
        result.seconds[name] = time.perf_counter() - start
    stamp["config"] = asdict(config)
    _write_stamp(out, stamp)
    return result
