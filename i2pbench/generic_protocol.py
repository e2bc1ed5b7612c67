"""The generic protocol: a run on any prepared data without a protocol file (`i2pbench run --data DATA
--test DATASET/SCENE ...`).

One cell per tested dataset: learned methods train on that dataset's train split of the data, and the
named scenes (every scene with test-split samples when only the dataset, or nothing, is named) are
tested. The prior, sample caps and evaluation settings are the `Protocol` defaults, which the run's
options (`--prior-noise`, `--rr-threshold`, `--max-samples`) change like any protocol's.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .errors import ConfigError, NotFoundError
from .protocol import Cell, Protocol, Selection, TestSet

GENERIC = "generic"


def prepared_datasets(data: Path) -> list[str]:
    """The datasets of a data root (its folders holding a manifest.json), sorted."""
    return sorted(p.name for p in Path(data).iterdir() if (p / "manifest.json").is_file()) if Path(data).is_dir() else []


def parse_tests(tests: Sequence[str]) -> dict[str, list[str]]:
    """`DATASET/SCENE` or `DATASET` values -> dataset -> scenes (empty: every test-split scene)."""
    out: dict[str, list[str]] = {}
    whole = set()
    for test in tests:
        dataset, _, scene = test.strip().strip("/").partition("/")
        if not dataset or "/" in scene:
            raise ConfigError(f"--test {test!r}: expected DATASET or DATASET/SCENE, e.g. tum/freiburg1_rpy")
        scenes = out.setdefault(dataset, [])
        if not scene:
            whole.add(dataset)
        elif scene not in scenes:
            scenes.append(scene)
    return {dataset: [] if dataset in whole else scenes for dataset, scenes in out.items()}


def generic_protocol(data: Path, tests: Sequence[str] = ()) -> Protocol:
    """The generic protocol over `data` testing `tests` (see the module docstring); NotFoundError names a
    tested dataset the data lacks."""
    found = prepared_datasets(data)
    wanted = parse_tests(tests) if tests else {dataset: [] for dataset in found}
    if not wanted:
        raise NotFoundError(f"{data}: no prepared dataset (<dataset>/manifest.json) to test")
    missing = sorted(set(wanted) - set(found))
    if missing:
        raise NotFoundError(f"--test: dataset(s) {missing} not prepared in {data}; it has: {', '.join(found) or 'none'}")
    cells = [
        Cell(name=dataset, label=f"trained on the {dataset} train split", train=[Selection(dataset, splits=["train"])],
             test=[TestSet(dataset, scene=scene) for scene in scenes] or [TestSet(dataset)])
        for dataset, scenes in wanted.items()
    ]  # fmt: skip
    named = ", ".join(f"{d}/{s}" for d, scenes in wanted.items() for s in scenes) or ""
    whole = ", ".join(d for d, scenes in wanted.items() if not scenes)
    tested = "; ".join(t for t in (named, f"every test-split scene of {whole}" if whole else "") if t)
    return Protocol(name=GENERIC, cells=cells, description=f"no protocol file (`run --test`): test {tested}; learned methods train on each dataset's train split.")
