"""Planning a benchmark run: the data index, the resolved methods, and the protocol expanded into jobs.

A prediction job is (method, cell, test scene, prior level); a fit job is (method, training set). Each
job is identified by a hash of everything that decides its results (method class, config and
fingerprint, the sample ids and the data's file hashes, evaluation settings, prior level and seed,
the i2pbench version), so a rerun finds finished jobs and a changed setting never reuses old results.
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from . import __version__
from .config import ConfigError, from_mapping, to_mapping
from .method import Method, create_method
from .protocol import Cell, PriorNoise, Protocol, Selection
from .reader import SampleReader, find_parts, part_metadata
from .sample import Sample
from .store import parameters_key, read_manifest


def even_subset(ids: Sequence[str], cap: int) -> list[str]:
    """`cap` ids evenly spaced over the sorted ids (all of them when cap is 0 or larger than the list)."""
    ids = sorted(ids)
    if cap <= 0 or cap >= len(ids):
        return ids
    picks = np.unique(np.round(np.linspace(0, len(ids) - 1, cap)).astype(int))
    return [ids[k] for k in picks]


class DataIndex:
    """Sample ids per (dataset, scene) and split of a data root, read from the id columns only."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self.ids: dict[tuple[str, str], dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
        self.parts: dict[tuple[str, str], list[Path]] = defaultdict(list)
        for part in find_parts(self.root):
            part_metadata(part)  # FormatError naming the file when it is not an I2P part
            key = (part.parts[-3], part.parts[-2])
            self.parts[key].append(part)
            table = pq.read_table(part, columns=["sample_id", "split"])
            for sid, split in zip(table["sample_id"].to_pylist(), table["split"].to_pylist()):
                self.ids[key][split].append(sid)
        if not self.parts:
            raise FileNotFoundError(f"{self.root}: no I2P parts (<dataset>/<scene>/part-*.parquet) found")

    def scenes(self, dataset: str, splits: Sequence[str]) -> list[str]:
        """Scenes of a dataset that hold samples of any of the splits, sorted."""
        return sorted(s for (d, s), by_split in self.ids.items() if d == dataset and any(by_split.get(x) for x in splits))

    def sample_ids(self, dataset: str, scene: str, splits: Sequence[str]) -> list[str]:
        """Sorted ids of a scene's samples in the splits (empty when the scene is absent)."""
        by_split = self.ids.get((dataset, scene), {})
        return sorted(sid for split in splits for sid in by_split.get(split, []))

    def fingerprint(self, dataset: str, scene: str) -> str:
        """A hash of a scene's files: the manifest's SHA-256 entries, else part names, sizes and times."""
        entry = ((read_manifest(self.root / dataset) or {}).get("scenes") or {}).get(scene)
        if entry and entry.get("files"):
            return parameters_key(entry["files"])
        stats = [(p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in self.parts[(dataset, scene)]]
        return parameters_key(stats)

    def pairing(self, dataset: str) -> str | None:
        """The `pairing` parameter the dataset was prepared with (None when its manifest does not say)."""
        manifest = read_manifest(self.root / dataset) or {}
        return (manifest.get("parameters") or {}).get("pairing")


@dataclass(frozen=True)
class MethodSpec:
    """A resolved method: its class (pickled by reference), config values and fingerprint."""

    name: str
    cls: type[Method]
    config: dict[str, Any]
    fingerprint: dict[str, Any]

    @property
    def uses_ground_truth(self) -> bool:
        return bool(self.cls.uses_ground_truth)

    @property
    def needs_training(self) -> bool:
        return bool(self.cls.needs_training)

    def instantiate(self) -> Method:
        """A fresh instance of the method with this config (in whichever process runs the job)."""
        return self.cls(from_mapping(self.cls.Config, self.config, f"config of method '{self.name}'"))

    def describe(self) -> dict[str, Any]:
        return {
            "class": f"{self.cls.__module__}:{self.cls.__qualname__}",
            "config": self.config,
            "fingerprint": self.fingerprint,
            "uses_ground_truth": self.uses_ground_truth,
            "needs_training": self.needs_training,
        }


def resolve_methods(names: Sequence[str], protocol: Protocol, overrides: Mapping[str, Mapping[str, Any]]) -> list[MethodSpec]:
    """Methods by name with their configs: protocol `[methods.NAME]` defaults, then CLI overrides."""
    if not names:
        raise ConfigError("no methods given")
    twice = sorted({n for n in names if list(names).count(n) > 1})
    if twice:
        raise ConfigError(f"method(s) listed twice: {twice}")
    stray = sorted(set(overrides) - set(names))
    if stray:
        raise ConfigError(f"config overrides for method(s) not being run: {stray}")
    specs = []
    for name in names:
        values = {**protocol.methods.get(name, {}), **overrides.get(name, {})}
        method = create_method(name, values)
        specs.append(MethodSpec(name, type(method), to_mapping(method.config), method.fingerprint()))
    return specs


@dataclass(frozen=True)
class TestScene:
    """One expanded test column of a cell."""

    label: str
    dataset: str
    scene: str
    sample_ids: tuple[str, ...]

    @property
    def key(self) -> str:
        return f"{self.dataset}/{self.scene}"


@dataclass(frozen=True)
class FitJob:
    """Training one method on one cell's training set (shared by cells with the same set)."""

    key: str
    method: MethodSpec
    protocol: str
    cell: str
    data: str
    selections: tuple[tuple[str, str, tuple[str, ...]], ...]  # (dataset, scene, sample ids)
    model_dir: str
    seed: int
    device: str


@dataclass(frozen=True)
class Job:
    """Predicting and scoring one method on one test scene of one cell at one prior level."""

    key: str
    method: MethodSpec
    cell: str
    test: TestScene
    prior: PriorNoise
    prior_seed: int
    main: bool  # the protocol's main prior level (the tables) rather than a sweep level
    evaluation: dict[str, Any]
    data: str
    model_dir: str | None
    job_dir: str
    correspondences_dir: str | None = None  # save the correspondences of the first samples here
    save_correspondences: int = 0


@dataclass
class Plan:
    """Everything a run will do, and the protocol test scenes the data lacks."""

    fit_jobs: list[FitJob]
    jobs: list[Job]
    tests: dict[str, list[TestScene]]  # cell -> expanded test columns, in protocol order
    missing: list[dict[str, str]] = field(default_factory=list)


def expand_tests(cell: Cell, index: DataIndex, max_per_scene: int) -> tuple[list[TestScene], list[dict[str, str]]]:
    """A cell's test sets as concrete scenes present in the data (and those that are missing)."""
    tests, missing, seen = [], [], set()
    for test in cell.test:
        scenes = [test.scene] if test.scene else index.scenes(test.dataset, test.splits)
        if not scenes:
            missing.append({"cell": cell.name, "dataset": test.dataset, "scene": "*", "splits": ",".join(test.splits)})
        for n, scene in enumerate(scenes, start=1):
            ids = index.sample_ids(test.dataset, scene, test.splits)
            if not ids:
                missing.append({"cell": cell.name, "dataset": test.dataset, "scene": scene, "splits": ",".join(test.splits)})
                continue
            if (test.dataset, scene) in seen:
                raise ConfigError(f"cell '{cell.name}' tests {test.dataset}/{scene} twice")
            seen.add((test.dataset, scene))
            tests.append(TestScene(test.label_of(scene, n), test.dataset, scene, tuple(even_subset(ids, max_per_scene))))
    return tests, missing


def training_selection(train: Sequence[Selection], index: DataIndex, cap: int) -> tuple[tuple[str, str, tuple[str, ...]], ...]:
    """The training samples of a cell per (dataset, scene), capped to `cap` in total (evenly spaced)."""
    per_scene = []
    for sel in train:
        for scene in sel.scenes or index.scenes(sel.dataset, sel.splits):
            ids = index.sample_ids(sel.dataset, scene, sel.splits)
            if ids:
                per_scene.append((sel.dataset, scene, ids))
    chosen = set(even_subset([sid for _, _, ids in per_scene for sid in ids], cap))
    return tuple((d, s, tuple(i for i in ids if i in chosen)) for d, s, ids in per_scene if chosen.intersection(ids))


def make_plan(protocol: Protocol, methods: Sequence[MethodSpec], index: DataIndex, run_dir: Path, device: str = "cpu", save_correspondences: int = 0) -> Plan:
    """Expand the protocol over the data into fit and prediction jobs, each keyed by its config hash.

    With `save_correspondences` = K, the main-prior job of the first cell that tests a scene saves the
    correspondences of the scene's first K samples under RUN/correspondences/<method>/ (for pictures)."""
    evaluation = protocol.evaluation.to_dict()
    tests, missing = {}, []
    for cell in protocol.cells:
        tests[cell.name], lost = expand_tests(cell, index, protocol.samples.max_per_scene)
        missing += lost
    fit_jobs: dict[str, FitJob] = {}
    jobs = []
    for method in methods:
        pictured: set[str] = set()
        for cell in protocol.cells:
            model_dir = None
            if method.needs_training:
                selections = training_selection(cell.train, index, protocol.samples.max_train)
                if not selections:
                    raise ConfigError(f"cell '{cell.name}': no training samples in {index.root} for {[to_mapping(s) for s in cell.train]}")
                fit_key = parameters_key(
                    {"method": method.describe(), "selections": selections, "data": [index.fingerprint(d, s) for d, s, _ in selections], "seed": protocol.prior.seed, "version": __version__}
                )
                model_dir = str(run_dir / "models" / method.name / fit_key)
                fit_jobs.setdefault(fit_key, FitJob(fit_key, method, protocol.name, cell.name, str(index.root), selections, model_dir, protocol.prior.seed, device))
            for test in tests[cell.name]:
                for level in protocol.prior.levels:
                    save = save_correspondences if level == protocol.prior.main and test.key not in pictured else 0
                    if save:
                        pictured.add(test.key)
                    spec = {
                        "method": method.describe(), "model": model_dir and Path(model_dir).name, "cell": cell.name,
                        "label": test.label, "dataset": test.dataset, "scene": test.scene, "sample_ids": test.sample_ids,
                        "data": index.fingerprint(test.dataset, test.scene), "evaluation": evaluation,
                        "prior": to_mapping(level), "prior_seed": protocol.prior.seed, "version": __version__,
                        "save_correspondences": save,
                    }  # fmt: skip
                    key = parameters_key(spec)
                    main = level == protocol.prior.main
                    pictures = str(run_dir / "correspondences" / method.name) if save else None
                    jobs.append(Job(key, method, cell.name, test, level, protocol.prior.seed, main, evaluation, str(index.root), model_dir, str(run_dir / "jobs" / key), pictures, save))
    return Plan(list(fit_jobs.values()), jobs, tests, missing)


class TrainSamples:
    """The training samples of a fit job: sized, indexable and re-iterable (for several epochs)."""

    def __init__(self, data: str | os.PathLike, selections: Sequence[tuple[str, str, Sequence[str]]]):
        self._readers = [SampleReader(data, datasets=[d], scenes=[s], sample_ids=list(ids)) for d, s, ids in selections]
        self._index = [(reader, entry) for reader in self._readers for entry in reader.index()]

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, k: int) -> Sample:
        reader, entry = self._index[k]
        return reader.read(*entry)

    def __iter__(self) -> Iterator[Sample]:
        for reader in self._readers:
            yield from reader
