"""The method interface every registration method implements, and the registry that finds methods.

A method is a `Method` subclass with a strict dataclass `Config`. The runner builds it with
`create_method(name, config_mapping)`, calls `fit(train_samples, fit_config, workdir)` once per
distinct training set of the protocol's cells when `needs_training` is set (training samples carry
their GT: training may use it; on a rerun `load(workdir)` replaces `fit`), then `predict(view, prior)`
for each test sample. `view` is a `SampleView`: it carries
the image, depth, intrinsics, cloud, colours and segments, never the GT pose or GT edges; touching
those raises `LeakError`. `prior` is the seeded, perturbed pose prior (4x4 T_cam_from_cloud).

Only a method that sets `uses_ground_truth = True` (the `oracle`) is handed the full `Sample`
instead of a view; every result of such a method is marked privileged in the run's outputs.

Methods are found by name: the built-ins below, then the entry-point group `i2pbench.methods`
(`name = "package.module:Class"` in an outside package's metadata), then `register_method`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from . import predictions
from .config import from_mapping
from .sample import ImageDerived, Sample

ENTRY_POINT_GROUP = "i2pbench.methods"

BUILTIN_METHODS = {
    "identity-prior": "i2pbench.methods.identity_prior:IdentityPrior",
    "oracle": "i2pbench.methods.oracle:Oracle",
    "predictions": "i2pbench.methods.predictions_file:PredictionsFile",
    "render-match": "i2pbench.methods.render_match:RenderMatch",
}

# Sample fields a method must not see at prediction time, and why.
HIDDEN_FIELDS = {
    "T_cam_from_cloud": "the ground-truth pose",
    "edges": "the ground-truth heterogeneous edges (made with the GT pose)",
    "overlap": "the image/cloud overlap (computed with the GT pose)",
    "source": "the raw files used, which include the raw pose files",
}


class LeakError(AttributeError):
    """A method tried to read ground truth it must not see at prediction time."""


class MissingPrediction(LookupError):
    """A method has no answer for this sample (recorded as status `missing`, a failed registration)."""


class MethodError(RuntimeError):
    """A method name cannot be resolved, or a method class is not a valid `Method`."""


@dataclass
class Prediction(predictions.Prediction):
    """What a method returns for one sample: a predictions-file `Prediction` plus per-stage timings.

    `pixels` (N,2 float32, u = column, v = row in stored-image pixels) and `points` (N,3 float32,
    cloud frame) are the 2D-3D correspondences, `scores` (N,) their confidences; `T_cam_from_cloud` is
    the method's own pose, or None to let the runner estimate it from the correspondences (`estimate_pose`).
    `timings` maps stage names to seconds (reported as `time_<stage>_s`; the runner's own stages
    `predict` and `pose` take precedence over stages of those names). `runtime_s`, when set, replaces
    the runner's wall-clock measure of `predict` (e.g. a runtime recorded by outside code).
    """

    timings: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        for stage, seconds in self.timings.items():
            if not isinstance(seconds, (int, float)) or not np.isfinite(seconds) or seconds < 0:
                raise ValueError(f"sample {self.sample_id}: timing '{stage}' is {seconds!r}, expected seconds >= 0")


def _read_only(array: np.ndarray | None) -> np.ndarray | None:
    if array is None:
        return None
    view = array.view()
    view.flags.writeable = False
    return view


class SampleView(ImageDerived):
    """What a method may see of a test sample: read-only arrays, no ground truth.

    Attributes: sample_id, dataset, scene, sequence, frame, split, image (HxWx3 uint8), depth (HxW
    uint16 or None), depth_scale, depth_m (float32 metres or None), intrinsics (3x3), points (Nx3
    float32), colors (Nx3 uint8), seg2d (HxW uint16 or None), seg3d (N int32 or None), width, height.
    Reading `T_cam_from_cloud`, `edges`, `overlap` or `source` raises LeakError.
    """

    __slots__ = (
        "sample_id", "dataset", "scene", "sequence", "frame", "split", "image", "depth", "depth_scale",
        "intrinsics", "points", "colors", "seg2d", "seg3d",
    )  # fmt: skip

    def __init__(self, sample: Sample):
        # Copy the allowed fields only: the view keeps no reference to the sample itself.
        set_ = object.__setattr__
        set_(self, "sample_id", sample.sample_id)
        for name in ("dataset", "scene", "sequence", "frame", "split", "depth_scale"):
            set_(self, name, getattr(sample, name))
        for name in ("image", "depth", "intrinsics", "points", "colors", "seg2d", "seg3d"):
            set_(self, name, _read_only(getattr(sample, name)))

    def __getattr__(self, name: str) -> Any:
        if name in HIDDEN_FIELDS:
            raise LeakError(f"{self.sample_id}: a method may not read '{name}' at prediction time ({HIDDEN_FIELDS[name]})")
        raise AttributeError(f"SampleView has no attribute '{name}'")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("SampleView is read-only")

    def __reduce__(self):
        raise TypeError("SampleView cannot be pickled")


@dataclass
class NoConfig:
    """The config of a method without options."""


@dataclass(frozen=True)
class FitConfig:
    """Run-level settings handed to `Method.fit`: the protocol cell, the global seed, the torch device."""

    protocol: str
    cell: str
    seed: int = 0
    device: str = "cpu"


class Method:
    """Base class of registration methods (see the module docstring for the contract)."""

    name: ClassVar[str] = ""
    Config: ClassVar[type] = NoConfig
    uses_ground_truth: ClassVar[bool] = False
    needs_training: ClassVar[bool] = False

    def __init__(self, config: Any = None):
        self.config = self.Config() if config is None else config

    def fit(self, train_samples: Iterable[Sample], config: FitConfig, workdir: Path) -> None:
        """Train on the cell's training samples (with GT) and save what `load` needs under `workdir`."""

    def load(self, workdir: Path) -> None:
        """Restore what an earlier `fit` saved under `workdir` (called instead of `fit` on a rerun)."""

    def fingerprint(self) -> dict[str, Any]:
        """Anything beyond the config that decides the results (e.g. an input file's hash); it is part
        of every job's config hash."""
        return {}

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        """Correspondences (and optionally a pose) for one test sample, given the pose prior."""
        raise NotImplementedError


_registered: dict[str, type[Method]] = {}


def register_method(cls: type[Method], name: str | None = None) -> type[Method]:
    """Register a Method subclass under `name` (default `cls.name`) for this process; usable as a decorator."""
    key = name or cls.name
    if not key:
        raise MethodError(f"{cls.__qualname__}: a method needs a name")
    _registered[key] = _checked(cls, key)
    return cls


def _checked(cls: Any, name: str) -> type[Method]:
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise MethodError(f"method '{name}' resolves to {cls!r}, which is not a subclass of i2pbench.method.Method")
    return cls


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available_methods() -> list[str]:
    """Names of every method that can be resolved: built-in, entry points and registered."""
    return sorted(set(BUILTIN_METHODS) | set(_entry_points()) | set(_registered))


def method_class(name: str) -> type[Method]:
    """The Method subclass registered under `name`; MethodError listing the known names otherwise."""
    if name in _registered:
        return _registered[name]
    if name in BUILTIN_METHODS:
        module, _, attr = BUILTIN_METHODS[name].partition(":")
        return _checked(getattr(importlib.import_module(module), attr), name)
    points = _entry_points()
    if name in points:
        try:
            loaded = points[name].load()
        except Exception as exc:  # an outside package failing to import: say which one
            raise MethodError(f"method '{name}': entry point {points[name].value!r} failed to load ({exc})") from exc
        return _checked(loaded, name)
    raise MethodError(f"unknown method '{name}'; known: {', '.join(available_methods())}")


def create_method(name: str, config: Mapping[str, Any] | None = None) -> Method:
    """An instance of method `name` with its Config built strictly from `config`."""
    cls = method_class(name)
    return cls(from_mapping(cls.Config, config, f"config of method '{name}'"))
