"""The generic `prepare` pipeline: scenes -> pairing tasks -> (workers) samples -> atomic parts.

For each scene not already done (`DatasetWriter.is_done`), the sequences' frames are cut into
`PairingTask`s; a `tasks.TaskRunner` (in this process or in each worker) loads the task's frames, builds
the cloud, pairs images with it and returns finished samples and skip records. A bad frame is skipped
and recorded in the manifest; under `strict` it stops the scene, which then leaves nothing behind.

Two ways to spread the work (`executor`):
- `local` / `process`: the tasks (fragments) run in this process or a pool of worker processes, in task
  order, and this process writes their samples, so the output does not depend on the number of workers;
- `ray`: every scene is one Ray task that runs its fragments and writes the scene's temporary files
  itself, on a file system the cluster shares, so no sample travels back to the driver; the driver
  renames them into place and updates the manifest, scene by scene in order. Same files as `local`.

Names (dataset, scenes, sequences) are checked before anything is written; a run that writes no sample
(and reuses none) ends with a ConversionError saying what was skipped and why.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Callable, Sequence
from contextlib import ExitStack, closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError, ConversionError
from ..executor import ExecutorConfig, map_tasks
from ..format import name_problem
from ..store import DatasetWriter, SceneWriter, StagedScene, parameters_key, read_manifest, scene_parameters
from .base import Converter
from .config import PrepareConfig
from .hooks import Annotator
from .pairing import PairingTask
from .tasks import TaskResult, init_worker, run_in_worker, worker

log = logging.getLogger(__name__)

REASON_HINTS = {
    "low_overlap": "lower --min-overlap (or shorten --fragment-frames)",
    "missing_pose": "check the pose files (every frame needs a camera-to-world pose)",
    "lost_tracking": "every pose is -inf/NaN: the scene has no usable poses",
}


@dataclass
class PrepareSummary:
    """Per scene: samples written by split, frames skipped by reason, or that it was already done; raw
    folders that were left out and why; scenes of the dataset that keep other parameters."""

    dataset_dir: Path
    written: dict[str, Counter] = field(default_factory=dict)
    skipped: dict[str, Counter] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)
    ignored: dict[str, str] = field(default_factory=dict)
    mixed_parameters: list[str] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return sum(sum(c.values()) for c in self.written.values())

    def skipped_total(self) -> Counter:
        total = Counter()
        for counts in self.skipped.values():
            total.update(counts)
        return total


def _ignored_text(ignored: dict[str, str]) -> str:
    return "".join(f"\n  left out {where}: {why}" for where, why in ignored.items())


def select_scenes(converter: Converter, wanted: Sequence[str] | None) -> list[str]:
    """The scenes to convert, in discovery order, their names checked; no scene found, or an unknown
    name, raises ConversionError saying what was expected and what was found."""
    available = converter.discover_scenes()
    if not available:
        layout = f"; expected {converter.layout}" if converter.layout else ""
        raise ConversionError(f"{converter.raw_root}: no {converter.name} scenes found{layout}{_ignored_text(converter.ignored())}")
    chosen = list(available)
    if wanted:
        unknown = [s for s in wanted if s not in available]
        if unknown:
            raise ConversionError(f"{converter.raw_root}: scene(s) {unknown} not found; found: {', '.join(available)}")
        chosen = [s for s in available if s in set(wanted)]
    for scene in chosen:
        check_name(converter, "scene", scene)
    return chosen


def check_name(converter: Converter, kind: str, name: str) -> None:
    """ConversionError when a scene or sequence name cannot name a folder (see `format.name_problem`)."""
    problem = name_problem(name)
    if problem:
        raise ConversionError(f"{converter.raw_root}: {converter.name} {kind} name {name!r} {problem}; rename its raw folder (nothing was written)")


def check_parameters(dataset_dir: Path, parameters: dict[str, Any], overwrite: bool) -> None:
    """Refuse to mix samples made with other parameters in one dataset unless `overwrite` is set. A scene
    that gave no sample pins nothing: its entry is replaced by the rerun (e.g. with another `--camera`)."""
    manifest = read_manifest(dataset_dir)
    if manifest is None or overwrite:
        return
    key = parameters_key(parameters)
    stale = sorted(s for s, e in manifest.get("scenes", {}).items() if e.get("n_samples") and e.get("parameters_key") != key)
    if stale:
        old = scene_parameters(manifest, stale[0])
        diff = {k: (old.get(k), parameters.get(k)) for k in sorted(set(old) | set(parameters)) if old.get(k) != parameters.get(k)}
        raise ConversionError(
            f"{dataset_dir}: scene(s) {stale} were prepared with other parameters (old, new): {diff}; "
            "pass --overwrite to replace them or choose another --out"
        )


def _absorb(writer: SceneWriter, result: TaskResult, strict: bool, seen: set[tuple]) -> None:
    """Add one task's samples and skips to its scene (each skipped frame and reason once); under `strict`
    a bad frame raises ConversionError."""
    for skip in result.skips:
        if strict and skip.bad_input:
            raise ConversionError(f"--strict: {skip.message()}")
        if (skip.sequence, skip.frame, skip.reason) not in seen:
            seen.add((skip.sequence, skip.frame, skip.reason))
            writer.skip(f"{skip.sequence}/{skip.frame}", skip.path, skip.reason, skip.detail)
    writer.add_rows(result.rows)


@dataclass(frozen=True)
class SceneJob:
    """One scene's pairing tasks and the writer whose temporary files they go to (a Ray task)."""

    scene: str
    tasks: tuple[PairingTask, ...]
    writer: DatasetWriter
    strict: bool


def convert_scene(job: SceneJob) -> StagedScene:
    """Run a scene's tasks in order in this worker and write its temporary files (the driver commits)."""
    from threadpoolctl import threadpool_limits

    writer = job.writer.scene_writer(job.scene)
    seen: set[tuple] = set()
    try:
        with threadpool_limits(1):
            for task in job.tasks:
                _absorb(writer, worker()(task), job.strict, seen)
    except BaseException:
        writer.abort()
        raise
    return writer.stage()


def _plan(converter: Converter, chosen: list[str], config: PrepareConfig, writer: DatasetWriter, summary: PrepareSummary) -> dict[str, list[PairingTask]]:
    """The pairing tasks of every chosen scene not done yet (sequence names checked; sequences without
    frames reported in `summary.ignored`)."""
    todo: dict[str, list[PairingTask]] = {}
    for scene in chosen:
        if writer.is_done(scene):
            log.info("%s: already prepared with these parameters; skipped (use --overwrite to redo)", scene)
            summary.reused.append(scene)
            continue
        tasks = []
        for sequence in converter.scene_sequences(scene):
            check_name(converter, "sequence", sequence)
            refs = converter.frame_refs(scene, sequence)
            if not refs:
                summary.ignored[f"{scene}/{sequence}"] = "the sequence has no frames"
            tasks += converter.make_tasks(refs, config)
        todo[scene] = tasks
    return todo


def prepare(
    converter: Converter,
    out: str | os.PathLike,
    config: PrepareConfig,
    scenes: Sequence[str] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    executor: ExecutorConfig = ExecutorConfig(),
    annotator: Callable[[], Annotator] | None = None,
) -> PrepareSummary:
    """Convert the converter's raw data into `out/<dataset>/`; returns what was written and skipped.

    `annotator` (required when `config.segmenter` is set: `i2pbench.segment.annotator_factory`) makes the
    annotator that fills seg2d/seg3d/edges. The work runs on `executor` (`i2pbench.executor`; see the
    module docstring); worker processes are spawned, which imports the calling script again: call this
    from a script under `if __name__ == "__main__":`. Raises ConversionError when nothing was written.
    """
    if (config.segmenter is None) != (annotator is None):
        raise ConfigError(f"segmenter {config.segmenter!r} and annotator {annotator!r}: give both (i2pbench.segment.annotator_factory(name)) or neither")
    check_name(converter, "dataset", converter.name)
    parameters = {**config.parameters(), "options": converter.parameters(), "converter_version": converter.version}
    chosen = select_scenes(converter, scenes)
    writer = DatasetWriter(out, converter.name, f"i2pbench.datasets:{converter.name}", converter.version, parameters, overwrite, config.media)
    check_parameters(writer.dataset_dir, parameters, overwrite)
    summary = PrepareSummary(writer.dataset_dir, ignored=dict(converter.ignored()))
    for where, why in summary.ignored.items():
        log.info("left out %s: %s", where, why)  # the summary carries them; the command prints them
    todo = _plan(converter, chosen, config, writer, summary)
    for scene in [s for s, tasks in todo.items() if not tasks]:  # every sequence empty: nothing to write
        summary.written[scene], summary.skipped[scene] = Counter(), Counter()
        del todo[scene]
    setup_args = (converter, config, annotator, executor.executor != "local")
    if executor.executor == "ray":
        _prepare_scenes_on_ray(todo, writer, config, executor, setup_args, summary, progress)
    else:
        _prepare_tasks(todo, writer, config, executor, setup_args, summary, progress)
    summary.mixed_parameters = list(writer.manifest.get("mixed_parameters", []))
    if summary.n_samples == 0 and not summary.reused:
        raise ConversionError(nothing_written(converter, summary))
    return summary


def _prepare_tasks(todo, writer: DatasetWriter, config: PrepareConfig, executor: ExecutorConfig, setup_args: tuple, summary: PrepareSummary, progress: bool) -> None:
    """local / process: the fragments of every scene in task order; this process writes them."""
    from tqdm import tqdm

    items = [task for tasks in todo.values() for task in tasks]
    outcomes = map_tasks(run_in_worker, items, executor, setup=init_worker, setup_args=setup_args, ordered=True)
    remaining = Counter(scene for scene, tasks in todo.items() for _ in tasks)
    current = None  # the scene being written (its tasks come in order)
    with closing(outcomes), ExitStack() as scene_stack:
        for outcome in outcomes:
            scene = outcome.item.refs[0].scene
            if current is None:  # the first task of a scene opens it
                current = scene
                sw = scene_stack.enter_context(writer.scene(scene))
                frames = sum(len(t.refs) for t in todo[scene])
                bar = scene_stack.enter_context(tqdm(total=frames, desc=scene, unit="frame", disable=not progress))
                seen: set[tuple] = set()
            result = outcome.result()
            _absorb(sw, result, config.strict, seen)
            bar.update(result.frames)
            bar.set_postfix(samples=sw.count, skipped=len(sw.skipped))
            remaining[scene] -= 1
            if remaining[scene] == 0:  # its last task: commit the scene before any other work
                scene_stack.close()
                current = None
                summary.written[scene] = Counter(sw.splits)
                summary.skipped[scene] = Counter(s["reason"] for s in sw.skipped)


def _prepare_scenes_on_ray(todo, writer: DatasetWriter, config: PrepareConfig, executor: ExecutorConfig, setup_args: tuple, summary: PrepareSummary, progress: bool) -> None:
    """ray: one task per scene writing its own temporary files; committed here in scene order. On a
    failure the scenes before it stay committed, the later ones' temporary files are removed."""
    from tqdm import tqdm

    jobs = [SceneJob(scene, tuple(tasks), writer, config.strict) for scene, tasks in todo.items()]
    outcomes = map_tasks(convert_scene, jobs, executor, setup=init_worker, setup_args=setup_args, ordered=True)
    failure: BaseException | None = None
    with closing(outcomes), tqdm(total=len(jobs), desc=writer.dataset, unit="scene", disable=not progress) as bar:
        for outcome in outcomes:
            if failure is not None:
                if outcome.ok:
                    outcome.value.abort()
                continue
            try:
                staged = outcome.result()
            except BaseException as exc:  # kept to raise once the later scenes' files are cleaned up
                failure = exc
                continue
            writer.commit(staged)
            summary.written[staged.scene] = Counter(staged.splits)
            summary.skipped[staged.scene] = Counter(s["reason"] for s in staged.skipped)
            bar.update(1)
    if failure is not None:
        raise failure


def nothing_written(converter: Converter, summary: PrepareSummary) -> str:
    """The error text of a run that wrote no sample: per scene what was skipped and why, and hints."""
    lines = [f"no samples written to {summary.dataset_dir}:"]
    hints: list[str] = []
    for scene, skipped in summary.skipped.items():
        reasons = ", ".join(f"{reason}: {n}" for reason, n in skipped.most_common()) or "no frames"
        lines.append(f"  {scene}: frames skipped ({reasons})")
        hints += converter.hints(scene)
        hints += [REASON_HINTS[r] for r in skipped if r in REASON_HINTS and skipped[r] == sum(skipped.values())]
    lines += [f"  left out {where}: {why}" for where, why in summary.ignored.items()]
    lines += [f"  hint: {hint}" for hint in dict.fromkeys(hints)]
    return "\n".join(lines)
