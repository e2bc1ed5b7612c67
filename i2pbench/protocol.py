"""Benchmark protocols: TOML files that say what to train on, what to test on and how to score.

A protocol has cells (one training set each, with the test scenes evaluated after training on it),
the evaluation settings (`evaluate.EvalConfig`: RR threshold, per-dataset RR thresholds, IR radii,
PnP setting, RANSAC seed), the pose-prior noise (rotation in
degrees and translation in metres, drawn per sample and level by `i2pbench.jobs.prior_for`), optional
prior-noise sweep levels, sample caps, per-method config defaults and the numbers the paper prints
(`[[published]]` rows, `i2pbench.published`, checked against the cells and column labels). Shipped
protocols live in `i2pbench/protocols/<name>.toml`; `load_protocol` takes such a name or a path to a user's file.
Every key is checked: an unknown key or a bad value is an error naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import os
import re
import string
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .config import from_mapping, load_toml, to_mapping
from .errors import ConfigError, ProtocolError
from .evaluate import EvalConfig
from .format import SPLITS
from .published import AVG, PublishedRow
from .sandbox import SandboxLimits


def _check_splits(splits: list[str], where: str) -> None:
    bad = [s for s in splits if s not in SPLITS]
    if bad or not splits:
        raise ValueError(f"{where} splits must be a non-empty list of {SPLITS}, got {splits}")


@dataclass(frozen=True)
class Selection:
    """Samples of one dataset: the listed scenes (all scenes found in the data when empty) and splits."""

    dataset: str
    scenes: list[str] = field(default_factory=list)
    splits: list[str] = field(default_factory=lambda: ["train"])

    def __post_init__(self) -> None:
        _check_splits(self.splits, "train")


@dataclass(frozen=True)
class TestSet:
    """Test scenes of one cell: one `scene` (shown as `label`, default its name), or every scene of the
    dataset found in the data when `scene` is empty, shown as `label` formatted with `{n}` (1-based
    position in sorted order) and `{scene}` (default: the scene name), e.g. `label = "SE-{n}"`."""

    dataset: str
    scene: str = ""
    label: str = ""
    splits: list[str] = field(default_factory=lambda: ["test"])

    def __post_init__(self) -> None:
        _check_splits(self.splits, "test")
        if self.label and not self.scene:
            try:
                formatted = self.label.format(n=1, scene="x")
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(f"label {self.label!r} may only use {{n}} and {{scene}} ({exc})") from None
            if formatted == self.label:
                raise ValueError(f"label {self.label!r} of a test set without 'scene' must contain {{n}} or {{scene}} (it names several scenes)")

    def label_of(self, scene: str, n: int) -> str:
        """The column label of the n-th (1-based) scene of this test set."""
        if not self.label:
            return scene
        return self.label.format(n=n, scene=scene) if not self.scene else self.label

    def label_pattern(self) -> re.Pattern[str] | None:
        """The column labels this test set can produce, as a regex (`SE-{n}` -> `SE-[0-9]+`); None for a
        test set of every scene without a label (its columns are whatever scenes the data has)."""
        if self.scene:
            return re.compile(re.escape(self.label_of(self.scene, 1)))
        if not self.label:
            return None
        fields = {"n": "[0-9]+", "scene": ".+"}
        return re.compile("".join(re.escape(literal) + fields.get(name or "", "") for literal, name, _, _ in string.Formatter().parse(self.label)))


@dataclass(frozen=True)
class Cell:
    """One training set and the test scenes evaluated after training on it (`A->B` columns).

    `init_from` names another cell whose trained model this cell's training starts from (fine-tuning, as
    the paper's KITTI model is fine-tuned from the indoor one); `methods` overrides method config keys in
    this cell only (e.g. `{ matr = { epochs = 2 } }`); `data` names the data variant (a root given to the
    run as `--data NAME=PATH`) the cell trains and tests on ("" = the run's default data)."""

    name: str
    train: list[Selection]
    test: list[TestSet]
    label: str = ""
    init_from: str = ""
    methods: dict[str, dict[str, Any]] = field(default_factory=dict)
    data: str = ""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"cell name must be non-empty without '/', got {self.name!r}")
        if not self.test:
            raise ValueError(f"cell '{self.name}' has no test sets")


@dataclass(frozen=True)
class PriorNoise:
    """One pose-prior noise level: a rotation of exactly `rotation_deg` about a random axis and a
    translation of exactly `translation_m` in a random direction."""

    rotation_deg: float
    translation_m: float

    def __post_init__(self) -> None:
        if self.rotation_deg < 0 or self.translation_m < 0:
            raise ValueError(f"prior noise must be non-negative, got {self.rotation_deg} deg / {self.translation_m} m")

    @property
    def is_zero(self) -> bool:
        return self.rotation_deg == 0 and self.translation_m == 0

    @property
    def key(self) -> str:
        return f"{self.rotation_deg:g}deg-{self.translation_m:g}m"


@dataclass(frozen=True)
class Prior:
    """The pose prior of the main tables, the seed of its per-sample draws, and optional sweep levels
    `[[rotation_deg, translation_m], ...]` (for the RR against prior noise figure)."""

    rotation_deg: float = 10.0
    translation_m: float = 0.2
    seed: int = 0
    sweep: list[tuple[float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        PriorNoise(self.rotation_deg, self.translation_m)
        for rotation_deg, translation_m in self.sweep:
            PriorNoise(rotation_deg, translation_m)

    @property
    def main(self) -> PriorNoise:
        return PriorNoise(self.rotation_deg, self.translation_m)

    @property
    def levels(self) -> list[PriorNoise]:
        """The main level followed by the sweep levels not equal to it, in file order."""
        out = [self.main]
        for rot, trans in self.sweep:
            level = PriorNoise(rot, trans)
            if level not in out:
                out.append(level)
        return out


@dataclass(frozen=True)
class SampleCaps:
    """Caps on samples: per test scene (evenly spaced over sorted ids) and per training set (0 = no cap),
    and the time a method may take on one test sample before it counts as a `timeout` failure."""

    max_per_scene: int = 0
    max_train: int = 0
    time_limit_s: float = 120.0

    def __post_init__(self) -> None:
        if self.max_per_scene < 0 or self.max_train < 0:
            raise ValueError("sample caps must be >= 0 (0 = no cap)")
        if not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be positive, got {self.time_limit_s}")


@dataclass(frozen=True)
class Protocol:
    """A whole protocol file (see the module docstring)."""

    name: str
    cells: list[Cell]
    description: str = ""
    table: str = ""  # the paper table(s) it reproduces
    evaluation: EvalConfig = field(default_factory=EvalConfig)  # thresholds, PnP setting, RANSAC seed
    prior: Prior = field(default_factory=Prior)
    samples: SampleCaps = field(default_factory=SampleCaps)
    sandbox: SandboxLimits = field(default_factory=SandboxLimits)  # resource limits per method worker
    methods: dict[str, dict[str, Any]] = field(default_factory=dict)  # per-method config defaults
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)  # row label -> {method = NAME, config keys...}
    published: list[PublishedRow] = field(default_factory=list)  # the paper's numbers for its table(s)
    source: str = ""  # the file it was read from (set by the loader)

    def __post_init__(self) -> None:
        if not self.cells:
            raise ValueError("a protocol needs at least one [[cells]] entry")
        names = [c.name for c in self.cells]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"cell names must be unique; repeated: {twice}")
        for name, table in self.methods.items():
            if not isinstance(table, dict):
                raise ValueError(f"[methods.{name}] must be a table of config keys")
        for label, table in self.variants.items():
            if not isinstance(table, dict) or not isinstance(table.get("method"), str):
                raise ValueError(f"[variants.{label}] must be a table with a `method` name (and `data` and config keys)")
        by_name = {c.name: c for c in self.cells}
        for cell in self.cells:
            seen = [cell.name]
            while by_name[seen[-1]].init_from:
                source = by_name[seen[-1]].init_from
                if source not in by_name:
                    raise ValueError(f"cell '{seen[-1]}': init_from '{source}' is not a cell of this protocol ({', '.join(by_name)})")
                if source in seen:
                    raise ValueError(f"cells {seen} fine-tune from each other in a loop")
                seen.append(source)
        check_published(self.published, self.cells)

    def with_options(self, prior: PriorNoise | None = None, sweep: list[tuple[float, float]] | None = None, max_per_scene: int | None = None) -> "Protocol":
        """A copy with the main prior, the sweep levels or the per-scene cap replaced (CLI overrides)."""
        new_prior = self.prior
        if prior is not None:
            new_prior = dataclasses.replace(new_prior, rotation_deg=prior.rotation_deg, translation_m=prior.translation_m)
        if sweep is not None:
            new_prior = dataclasses.replace(new_prior, sweep=list(sweep))
        samples = self.samples if max_per_scene is None else dataclasses.replace(self.samples, max_per_scene=max_per_scene)
        return dataclasses.replace(self, prior=new_prior, samples=samples)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly values of the resolved protocol (stored in the run's config)."""
        return to_mapping(self)


def check_published(rows: Sequence[PublishedRow], cells: Sequence[Cell]) -> None:
    """Raise ValueError naming the row (`published[k]`) and the key for a row whose cell or dataset the
    protocol lacks, or whose value key is neither a label of the row's test columns, nor AVG, nor one of
    the row's `paper_columns` (a paper-only column may not shadow a protocol label either)."""
    by_name = {c.name: c for c in cells}
    for k, row in enumerate(rows):
        where = f"published[{k}] ({row.describe()})"
        if row.cell and row.cell not in by_name:
            raise ValueError(f"{where}: unknown cell '{row.cell}'; the protocol's cells: {', '.join(by_name)}")
        tests = [t for c in cells if row.cell in ("", c.name) for t in c.test]
        if row.dataset:
            datasets = sorted({t.dataset for t in tests})
            if row.dataset not in datasets:
                raise ValueError(f"{where}: key 'dataset': '{row.dataset}' is not tested there; datasets: {', '.join(datasets)}")
            tests = [t for t in tests if t.dataset == row.dataset]
        columns = {t.label or t.scene: p for t in tests if (p := t.label_pattern()) is not None}
        for key in row.values:
            is_label = any(p.fullmatch(key) for p in columns.values())
            if key in row.paper_columns and is_label:
                raise ValueError(f"{where}: key 'paper_columns' lists '{key}', which is a column label of the protocol")
            if not (is_label or key == AVG or key in row.paper_columns):
                labels = ", ".join(columns) or "none fixed"
                raise ValueError(f"{where}: key 'values.{key}' is neither a column label ({labels}) nor {AVG} nor listed in 'paper_columns'")


def shipped_protocols() -> list[str]:
    """Names of the protocol files shipped in `i2pbench/protocols/`."""
    folder = resources.files("i2pbench.protocols")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def looks_like_path(text: str | Path) -> bool:
    """Whether a protocol argument names a file (has a path separator or ends in `.toml`) rather than a
    shipped protocol: names resolve before paths, so a folder called `demo` never hides `demo`."""
    text = str(text)
    return text.endswith(".toml") or "/" in text or (os.sep != "/" and os.sep in text)


def protocol_path(name_or_path: str | Path) -> Path:
    """The file of a shipped protocol name, or of a path (see `looks_like_path`)."""
    if looks_like_path(name_or_path):
        path = Path(name_or_path)
        if not path.is_file():
            raise ProtocolError(f"{path}: no such protocol file")
        return path
    shipped = resources.files("i2pbench.protocols") / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise ProtocolError(f"unknown protocol '{name_or_path}'; shipped: {', '.join(shipped_protocols())} (a file path needs a '/' or a .toml suffix)")
    return Path(str(shipped))


def load_protocol(name_or_path: str | Path) -> Protocol:
    """Read and validate a protocol (shipped name or path); ProtocolError names the file and the key."""
    path = protocol_path(name_or_path)
    try:
        data = load_toml(path)
        if "source" in data:
            raise ConfigError(f"{path}: key 'source' is set by the loader, not the file")
        return dataclasses.replace(from_mapping(Protocol, data, str(path)), source=str(path))
    except ProtocolError:
        raise
    except ConfigError as exc:
        raise ProtocolError(str(exc)) from None
