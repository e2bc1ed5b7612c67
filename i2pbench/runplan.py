"""Planning a benchmark run: the data index, the resolved methods, and the protocol expanded into jobs.

A prediction job is (method, cell, test scene, prior level); a fit job is (method, training set). Each
job is identified by a hash of everything that decides its results (method class, config and
fingerprint, the sample ids and the data's file hashes, evaluation settings, prior level and seed,
the i2pbench version), so a rerun finds finished jobs and a changed setting never reuses old results.
"""

from __future__ import annotations

import dataclasses
import os
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from . import __version__
from .config import from_mapping, tomllib, to_mapping
from .errors import ConfigError, NotFoundError
from .isolation import Confinement, zygote_preload
from .method import Method, create_method
from .protocol import Cell, PriorNoise, Protocol, Selection
from .reader import SampleReader, find_parts, part_metadata
from .runfiles import RunFiles
from .sample import Sample
from .sandbox import IN_PROCESS, module_reads, sandbox_level
from .manifest import verified_sha256
from .store import parameters_key, scene_files


def even_subset(ids: Sequence[str], cap: int) -> list[str]:
    """`cap` ids evenly spaced over the sorted ids (all of them when cap is 0 or larger than the list)."""
    ids = sorted(ids)
    if cap <= 0 or cap >= len(ids):
        return ids
    picks = np.unique(np.round(np.linspace(0, len(ids) - 1, cap)).astype(int))
    return [ids[k] for k in picks]


SEGMENT_COLUMNS = frozenset({"seg2d", "seg3d"})  # what a method declaring the `segments` input reads


class DataIndex:
    """Sample ids per (dataset, scene) and split of a data root, read from the id columns only."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root).resolve()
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
            raise NotFoundError(f"{self.root}: no I2P parts (<dataset>/<scene>/part-*.parquet) found")

    def scenes(self, dataset: str, splits: Sequence[str]) -> list[str]:
        """Scenes of a dataset that hold samples of any of the splits, sorted."""
        return sorted(s for (d, s), by_split in self.ids.items() if d == dataset and any(by_split.get(x) for x in splits))

    def sample_ids(self, dataset: str, scene: str, splits: Sequence[str]) -> list[str]:
        """Sorted ids of a scene's samples in the splits (empty when the scene is absent)."""
        by_split = self.ids.get((dataset, scene), {})
        return sorted(sid for split in splits for sid in by_split.get(split, []))

    def fingerprint(self, dataset: str, scene: str) -> str:
        """A hash of a scene's files by their content: the SHA-256 of every sample and cloud table, each
        checked against the manifest's (`manifest.verified_sha256`: FormatError naming a changed file),
        so results computed on other bytes are never reused."""
        scene_dir = self.root / dataset / scene
        return parameters_key({p.name: verified_sha256(p) for p in scene_files(scene_dir)})

    def has_segments(self, dataset: str, scene: str) -> bool:
        """Whether every sample of a scene has seg2d and every cloud seg3d: the null counts of those
        columns in the scene's sample and cloud tables (read column by column; their Parquet statistics
        cannot tell, binary and list columns carry none)."""
        found = set()
        for path in scene_files(self.root / dataset / scene):
            table = pq.ParquetFile(path)
            for name in SEGMENT_COLUMNS & set(table.schema_arrow.names):
                if table.read(columns=[name]).column(name).null_count:
                    return False
                found.add(name)
        return found == SEGMENT_COLUMNS


INFERENCE_ONLY = "inference_only"  # dataclass field metadata key: the field does not change a trained model


def training_config(cls: type, config: Mapping[str, Any]) -> dict[str, Any]:
    """The values of a method config that decide its trained model: every field except those declared
    `dataclasses.field(..., metadata={"inference_only": True})`."""
    inference = {f.name for f in dataclasses.fields(cls) if f.metadata.get(INFERENCE_ONLY)}
    return {k: v for k, v in config.items() if k not in inference}


def _spec_config(method: Method) -> dict[str, Any]:
    """A method's config as the plain values a spec keeps, every path made absolute (methods run with a
    scratch folder as their working directory, `i2pbench.isolation`)."""
    config = method.config
    paths = {f.name: getattr(config, f.name).resolve() for f in dataclasses.fields(config) if isinstance(getattr(config, f.name), Path)}
    return to_mapping(dataclasses.replace(config, **paths))


def _grants(method: Method) -> dict[str, tuple[str, ...]]:
    """What a method's sandbox grants beyond its package and model (`Method.sandbox_reads`, `sandbox_writes`)."""
    return {"reads": tuple(str(Path(p).resolve()) for p in method.sandbox_reads()), "writes": tuple(str(Path(p).resolve()) for p in method.sandbox_writes())}


@dataclass(frozen=True)
class MethodSpec:
    """A resolved method row: its label (the row name in results and tables), the registered method it
    runs, its class (pickled by reference), config values and fingerprint."""

    label: str
    name: str
    cls: type[Method]
    config: dict[str, Any]
    fingerprint: dict[str, Any]
    data: str = ""  # the data variant the row runs on ("" = the cell's)
    reads: tuple[str, ...] = ()  # files its sandboxed workers may read (`Method.sandbox_reads`) ...
    writes: tuple[str, ...] = ()  # ... and write (`Method.sandbox_writes`)

    @property
    def uses_ground_truth(self) -> bool:
        return bool(self.cls.uses_ground_truth)

    @property
    def needs_training(self) -> bool:
        return bool(self.cls.needs_training)

    @property
    def uses_prior(self) -> bool:
        return bool(self.cls.uses_prior)

    def instantiate(self, device: str = "cpu") -> Method:
        """A fresh instance of the method with this config (in whichever process runs the job)."""
        return self.cls(from_mapping(self.cls.Config, self.config, f"config of method '{self.label}'"), device=device)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "class": f"{self.cls.__module__}:{self.cls.__qualname__}",
            "config": self.config,
            "fingerprint": self.fingerprint,
            "uses_ground_truth": self.uses_ground_truth,
            "needs_training": self.needs_training,
            "inputs": sorted(self.cls.inputs),
            "data": self.data,
        }

    def in_cell(self, overrides: Mapping[str, Any]) -> MethodSpec:
        """This row with a cell's own config overrides (`[[cells]] methods.NAME = {...}`), checked."""
        if not overrides:
            return self
        method = create_method(self.name, {**self.config, **overrides})
        return dataclasses.replace(self, config=_spec_config(method), **_grants(method))

    def training_key(self) -> dict[str, Any]:
        """What decides this row's trained model: the class, the training fields of the config, the fingerprint."""
        return {"class": f"{self.cls.__module__}:{self.cls.__qualname__}", "config": training_config(self.cls.Config, self.config), "fingerprint": self.fingerprint}


def parse_method_rows(text: str) -> list[tuple[str, str | None, dict[str, Any]]]:
    """`--methods` text as (label, method name or None, config) rows: `name`, or `label=name{key = value, ...}`
    (the braces hold a TOML inline table; commas inside braces do not split rows)."""
    rows, depth, start = [], 0, 0
    for k, char in enumerate(text + ","):
        depth += {"{": 1, "}": -1}.get(char, 0)
        if char == "," and depth == 0:
            item = text[start:k].strip()
            start = k + 1
            if item:
                rows.append(_method_row(item))
    if depth:
        raise ConfigError(f"--methods {text!r}: unbalanced braces")
    return rows


def _method_row(item: str) -> tuple[str, str | None, dict[str, Any]]:
    label, eq, rest = item.partition("=")
    if not eq:
        return item, None, {}
    name, brace, table = rest.strip().partition("{")
    config = {}
    if brace:
        try:
            config = tomllib.loads(f"v = {{{table.strip()}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--methods {item!r}: the braces must hold a TOML inline table ({exc})") from None
    if not label.strip() or not name.strip():
        raise ConfigError(f"--methods {item!r}: expected LABEL=METHOD or LABEL=METHOD{{key = value}}")
    return label.strip(), name.strip(), config


def resolve_methods(rows: Sequence[str | tuple[str, str | None, dict[str, Any]]], protocol: Protocol, overrides: Mapping[str, Mapping[str, Any]]) -> list[MethodSpec]:
    """Method rows with their configs. A row is a method name, a label of the protocol's `[variants]`, or
    (label, method, config) from `parse_method_rows`; its config is the protocol's `[methods.NAME]`
    defaults, then the variant's values, then the CLI overrides of that label (`--set LABEL.KEY=VALUE`)."""
    if not rows:
        raise ConfigError("no methods given")
    parsed = [(row, None, {}) if isinstance(row, str) else row for row in rows]
    labels = [label for label, _, _ in parsed]
    twice = sorted({n for n in labels if labels.count(n) > 1})
    if twice:
        raise ConfigError(f"method row(s) listed twice: {twice}")
    stray = sorted(set(overrides) - set(labels))
    if stray:
        raise ConfigError(f"config overrides for method row(s) not being run: {stray}")
    specs = []
    for label, name, config in parsed:
        data = ""
        if name is None and label in protocol.variants:
            variant = dict(protocol.variants[label])
            name, data, config = variant.pop("method"), variant.pop("data", ""), variant
        name = name or label
        values = {**protocol.methods.get(name, {}), **config, **overrides.get(label, {})}
        method = create_method(name, values)
        specs.append(MethodSpec(label, name, type(method), _spec_config(method), method.fingerprint(), data, **_grants(method)))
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
    """Training one method on one cell's training set; rows whose training key is equal share it."""

    key: str
    method: MethodSpec
    protocol: str
    cell: str
    data: str
    selections: tuple[tuple[str, str, tuple[str, ...]], ...]  # (dataset, scene, sample ids)
    model_dir: str
    seed: int
    device: str
    isolated: bool = True
    preload: tuple[str, ...] = ()  # modules the isolation zygote imports once
    confinement: Confinement = Confinement(IN_PROCESS)  # its workers' sandbox; its `hidden` paths an isolated method must not reach
    init_model: str | None = None  # the model this training starts from (a fine-tune cell's `init_from`)


@dataclass(frozen=True)
class Job:
    """Predicting one method row on one test scene of one cell at one prior level (scoring is apart)."""

    key: str
    method: MethodSpec
    cell: str
    test: TestScene
    prior: PriorNoise
    prior_seed: int
    main: bool  # the protocol's main prior level (the tables) rather than a sweep level
    data: str
    model_dir: str | None
    job_dir: str
    device: str = "cpu"
    time_limit_s: float = 120.0
    isolated: bool = True
    preload: tuple[str, ...] = ()
    confinement: Confinement = Confinement(IN_PROCESS)

    @property
    def sandbox(self) -> str:
        """The sandbox level of its rows (`i2pbench.sandbox`)."""
        return self.confinement.level if self.isolated and not self.method.uses_ground_truth else IN_PROCESS

    def record(self) -> dict[str, Any]:
        """job.json: what scoring and reports need to know of the job (everything but the method object)."""
        return {
            "key": self.key, "label": self.method.label, "method": self.method.describe(), "privileged": self.method.uses_ground_truth,
            "cell": self.cell, "test": to_mapping(self.test), "prior": to_mapping(self.prior), "prior_seed": self.prior_seed,
            "main": self.main, "device": self.device, "isolated": self.isolated and not self.method.uses_ground_truth, "sandbox": self.sandbox, "model": self.model_dir and Path(self.model_dir).name,
            "data": self.data,
        }  # fmt: skip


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


DEFAULT_DATA = "default"


def make_plan(protocol: Protocol, methods: Sequence[MethodSpec], data: Mapping[str, DataIndex], files: RunFiles, models: Path, device: str = "cpu", isolated: bool = True, sandboxed: bool = True) -> Plan:
    """Expand the protocol over the data into fit and prediction jobs, each keyed by a hash of what
    decides its output. `data` maps data variant names to their index (`DEFAULT_DATA` for the run's
    default); a row's `data` wins over its cell's. A fit job's key holds the method's training key
    (inference-only config fields left out, the cell's overrides in), the training samples and their data
    hashes, the key of the model it starts from (`init_from`), the seed and the version; its model lives in
    `models/<method>/<key>/`. A prediction job's key holds the method row's whole description, its model's
    key, the test samples and their data hashes, the prior level and seed, isolation, the sandbox level and the version:
    never the evaluation settings, so a changed threshold re-scores without predicting."""

    def index_of(method: MethodSpec | None, cell: Cell) -> DataIndex:
        name = (method.data if method is not None else "") or cell.data or DEFAULT_DATA
        if name not in data:
            raise ConfigError(f"cell '{cell.name}'" + (f", row '{method.label}'" if method is not None and method.data else "") + f": no data variant '{name}'; the run has {sorted(data)} (give it as --data {name}=PATH)")
        return data[name]

    tests: dict[str, list[TestScene]] = {}
    missing: list[dict[str, str]] = []
    for cell in protocol.cells:
        tests[cell.name], lost = expand_tests(cell, index_of(None, cell), protocol.samples.max_per_scene)
        missing += lost
    preload = zygote_preload({m.cls.__module__ for m in methods})
    hidden = tuple(str(p) for p in (*(index.root for index in data.values()), files.root, models))
    sandbox = sandbox_level(isolated, sandboxed)

    def isolation(method: MethodSpec) -> dict[str, Any]:
        """The isolation fields of a row's jobs: its workers read i2pbench, its modules and the files it
        declares, and write the files it declares."""
        for path in (*method.reads, *method.writes):
            if any(Path(path).is_relative_to(h) or Path(h).is_relative_to(path) for h in map(Path, hidden)):
                raise ConfigError(f"method row '{method.label}' asks for access to {path}, which is or holds the data, the RUN folder or the model store")
        reads = (*module_reads(["i2pbench", method.cls.__module__]), *method.reads)
        return {"isolated": isolated, "preload": preload, "confinement": Confinement(sandbox, protocol.sandbox, hidden, reads, method.writes)}
    by_name = {c.name: c for c in protocol.cells}
    fit_jobs: dict[str, FitJob] = {}
    jobs = []

    def fit_of(method: MethodSpec, cell: Cell) -> FitJob:
        """The fit job of a row in a cell (and, for a fine-tune cell, of the cells it starts from)."""
        spec, index = method.in_cell(cell.methods.get(method.name, {})), index_of(method, cell)
        selections = training_selection(cell.train, index, protocol.samples.max_train)
        if not selections:
            raise ConfigError(f"cell '{cell.name}': no training samples in {index.root} for {[to_mapping(s) for s in cell.train]}")
        source = fit_of(method, by_name[cell.init_from]) if cell.init_from else None
        fit_key = parameters_key(
            {"method": spec.training_key(), "selections": selections, "data": [index.fingerprint(d, s) for d, s, _ in selections], "init": source and source.key, "seed": protocol.prior.seed, "version": __version__}
        )  # fmt: skip
        model_dir = str(models / method.name / fit_key)
        return fit_jobs.setdefault(fit_key, FitJob(fit_key, spec, protocol.name, cell.name, str(index.root), selections, model_dir, protocol.prior.seed, device, **isolation(spec), init_model=source and source.model_dir))

    for method in methods:
        for cell in protocol.cells:
            spec, index = method.in_cell(cell.methods.get(method.name, {})), index_of(method, cell)
            model_dir = fit_of(method, cell).model_dir if method.needs_training else None
            for test in (tests[cell.name] if index is index_of(None, cell) else expand_tests(cell, index, protocol.samples.max_per_scene)[0]):
                for level in protocol.prior.levels:
                    # a method that ignores the prior answers once per sample: every level shares that job's predictions
                    prior = {"prior": to_mapping(level), "prior_seed": protocol.prior.seed} if spec.uses_prior else {"prior": None}
                    key = parameters_key({
                        "method": spec.describe(), "label": spec.label, "model": model_dir and Path(model_dir).name, "cell": cell.name,
                        "test_label": test.label, "dataset": test.dataset, "scene": test.scene, "sample_ids": test.sample_ids,
                        "data": index.fingerprint(test.dataset, test.scene), **prior, "isolated": isolated, "sandbox": sandbox, "version": __version__,
                    })  # fmt: skip
                    main = level == protocol.prior.main
                    jobs.append(Job(key, spec, cell.name, test, level, protocol.prior.seed, main, str(index.root), model_dir, str(files.job(key)), device, protocol.samples.time_limit_s, **isolation(spec)))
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
