"""The generic `prepare` pipeline: scenes -> pairing tasks -> parts -> (workers) temporary files -> atomic scenes.

For each scene not already done (`DatasetWriter.is_done`), the sequences' frames are cut into
`PairingTask`s (fragments; KITTI: one per frame), and those, in order, into parts of whole tasks holding
at least PART_IMAGES image frames (`part_jobs`): the parts are the executor's tasks, on every back end
(`local`: in this process; `process`: a pool of spawned workers; `ray`: Ray actors). A worker runs its
part's tasks with its `tasks.TaskRunner` (load the frames, build the cloud, pair images with it, encode
the samples) and writes the part's own temporary sample and cloud tables (`write_part`; on a cluster
they go to the file system it shares, so no sample travels back to the driver). This process commits a
scene once its last part is in, scene by scene in order: it renames the parts' files into place
numbered in part order and records the scene in the manifest. The cut depends on the tasks alone, so
the files are byte-identical whatever the executor and the number of workers.

A bad frame is skipped and recorded in the manifest; under `strict` it stops the run: the scenes before
it stay committed, nothing of its scene or a later one is left behind. A killed run leaves only
temporary files, which the next run removes before it writes the scene again. Names (dataset, scenes,
sequences) are checked before anything is written; a run that writes no sample (and reuses none) ends
with a ConversionError saying what was skipped and why.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Callable, Sequence
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError, ConversionError
from ..executor import ExecutorConfig, map_tasks
from ..format import name_problem
from ..store import DatasetWriter, SceneWriter, StagedScene, parameters_key, read_manifest, scene_parameters, skip_entry
from .base import Converter
from .config import PrepareConfig
from .hooks import Annotator
from .pairing import PairingTask
from .records import FrameSkip
from .tasks import init_worker, worker

log = logging.getLogger(__name__)

# Image frames per part (at least; whole pairing tasks): the unit of parallel work and of the part files,
# ~13 MB of samples at 640x480 with the default media, several tasks per worker on a 200-frame sequence.
PART_IMAGES = 20

REASON_HINTS = {
    "low_overlap": "lower --min-overlap (or shorten --fragment-frames)",
    "missing_pose": "check the pose files (every frame needs a camera-to-world pose)",
    "lost_tracking": "every pose is -inf/NaN: the scene has no usable poses",
}


@dataclass
class PrepareSummary:
    """Per scene: samples written by split, frames skipped by reason, or that it was already done; raw
    folders that were left out and why; scenes of the dataset that keep other parameters; how many
    tasks (parts) the run made and how many worker processes ran them."""

    dataset_dir: Path
    written: dict[str, Counter] = field(default_factory=dict)
    skipped: dict[str, Counter] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)
    ignored: dict[str, str] = field(default_factory=dict)
    mixed_parameters: list[str] = field(default_factory=list)
    tasks: int = 0
    workers: int = 0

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


@dataclass(frozen=True)
class PartJob:
    """One task of the executor: consecutive pairing tasks of one scene (whole fragments; KITTI: frames)
    that one worker turns into the scene's part number `index`, written to that part's own temporary
    sample and cloud tables through `writer` (not opened yet); the process that owns the manifest commits."""

    scene: str
    index: int
    tasks: tuple[PairingTask, ...]
    writer: SceneWriter
    strict: bool

    @property
    def frames(self) -> int:
        return sum(len(t.refs) for t in self.tasks)


@dataclass(frozen=True)
class PartResult:
    """A part written to temporary files, the frames it left out (in task order), and the id of the
    process that wrote it."""

    staged: StagedScene
    skips: tuple[FrameSkip, ...]
    pid: int


def write_part(job: PartJob) -> PartResult:
    """Run a part's pairing tasks in order in this worker and write the part's temporary files; under
    `strict` a bad frame raises ConversionError and the part's files are removed."""
    from threadpoolctl import threadpool_limits

    skips: list[FrameSkip] = []
    try:
        # Per-point work is (N,3)@(3,3) products: BLAS threads only contend with the other workers.
        with threadpool_limits(1):
            for task in job.tasks:
                result = worker()(task)
                bad = [skip for skip in result.skips if job.strict and skip.bad_input]
                if bad:
                    raise ConversionError(f"--strict: {bad[0].message()}")
                job.writer.add_rows(result.rows)
                skips += result.skips
    except BaseException:
        job.writer.abort()
        raise
    return PartResult(job.writer.stage(), tuple(skips), os.getpid())


def part_jobs(writer: DatasetWriter, scene: str, tasks: Sequence[PairingTask], strict: bool) -> list[PartJob]:
    """A scene's pairing tasks cut into parts of whole tasks holding at least PART_IMAGES image frames
    each (the last one fewer): the cut depends on the tasks alone, never on the workers."""
    groups: list[list[PairingTask]] = [[]]
    for task in tasks:
        if sum(len(t.images) for t in groups[-1]) >= PART_IMAGES:
            groups.append([])
        groups[-1].append(task)
    return [PartJob(scene, k, tuple(group), writer.scene_writer(scene, k), strict) for k, group in enumerate(groups) if group]


def commit_scene(writer: DatasetWriter, scene: str, parts: Sequence[PartResult]) -> StagedScene:
    """Commit a scene's parts (in part order) as one scene: its skipped frames each recorded once (a frame
    can be left out by several overlapping tasks) and logged here, in the process that owns the manifest."""
    seen: set[tuple] = set()
    skipped = []
    for skip in (s for part in parts for s in part.skips):
        if (skip.sequence, skip.frame, skip.reason) not in seen:
            seen.add((skip.sequence, skip.frame, skip.reason))
            skipped.append(skip_entry(f"{skip.sequence}/{skip.frame}", skip.path, skip.reason, skip.detail))
    staged = StagedScene.joined(scene, [part.staged for part in parts], skipped)
    writer.commit(staged)
    return staged


def _plan(converter: Converter, chosen: list[str], config: PrepareConfig, writer: DatasetWriter, summary: PrepareSummary) -> dict[str, list[PairingTask]]:
    """The pairing tasks of every chosen scene not done yet (sequence names checked; sequences without
    frames reported in `summary.ignored`)."""
    todo: dict[str, list[PairingTask]] = {}
    for scene in chosen:
        if writer.is_done(scene):
            log.info("%s: already prepared with these parameters; skipped (use --overwrite to redo)", scene)
            summary.reused.append(scene)
            continue
        writer.clear_temporaries(scene)  # what a killed run left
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
    jobs = [job for scene, tasks in todo.items() for job in part_jobs(writer, scene, tasks, config.strict)]
    summary.tasks = len(jobs)
    _run_parts(jobs, writer, executor, (converter, config, annotator, 1 if executor.executor == "local" else executor.workers), summary, progress)
    summary.mixed_parameters = list(writer.manifest.get("mixed_parameters", []))
    if summary.n_samples == 0 and not summary.reused:
        raise ConversionError(nothing_written(converter, summary))
    return summary


def _run_parts(jobs: list[PartJob], writer: DatasetWriter, executor: ExecutorConfig, setup_args: tuple, summary: PrepareSummary, progress: bool) -> None:
    """Write the parts on the executor's workers, in any number at once, and commit each scene here, in
    scene order, once its last part is in. On a failure the scenes before it stay committed and every
    later scene's temporary files are removed (the workers are stopped first)."""
    import cv2
    from tqdm import tqdm

    opencv_threads = cv2.getNumThreads()  # this process works as one of the workers: init_worker may lower it
    remaining = Counter(job.scene for job in jobs)
    done: dict[str, list[PartResult]] = {}
    pids: set[int] = set()
    outcomes = map_tasks(write_part, jobs, executor, setup=init_worker, setup_args=setup_args, ordered=True, driver_works=True)
    try:
        with closing(outcomes), tqdm(total=sum(job.frames for job in jobs), desc=writer.dataset, unit="frame", disable=not progress) as bar:
            for outcome in outcomes:
                part = outcome.result()
                scene = outcome.item.scene
                done.setdefault(scene, []).append(part)
                pids.add(part.pid)
                bar.update(outcome.item.frames)
                remaining[scene] -= 1
                if remaining[scene] == 0:
                    staged = commit_scene(writer, scene, done.pop(scene))
                    summary.written[scene] = Counter(staged.splits)
                    summary.skipped[scene] = Counter(s["reason"] for s in staged.skipped)
    except BaseException:
        for scene in [s for s, n in remaining.items() if n > 0]:
            writer.clear_temporaries(scene)
        raise
    finally:
        summary.workers = len(pids)
        cv2.setNumThreads(opencv_threads)


def parallelism(summary: PrepareSummary, executor: ExecutorConfig) -> tuple[str, str | None]:
    """What ran in parallel, said after a run: how many tasks (parts) it made and how many workers ran
    them, and a warning when the workers asked for outnumber the tasks (or `local` ignores them)."""
    ran = f"{summary.tasks} task(s) (parts of at least {PART_IMAGES} image frames, whole fragments) ran on {summary.workers} worker(s) ({executor.executor})"
    if executor.executor == "local" and executor.workers > 1:
        return ran, f"--executor local runs every task in this process: --workers {executor.workers} is ignored (leave --executor out, or use process or ray)"
    if executor.workers > summary.tasks and not executor.address:
        return ran, f"--workers {executor.workers} exceeds the {summary.tasks} task(s): at most {summary.tasks} worker(s) had work (scenes split into parts of at least {PART_IMAGES} image frames)"
    return ran, None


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
