"""The method interface every registration method implements, and the registry that finds methods.

A method is a `Method` subclass with a `name` and a strict dataclass `Config`. The runner builds it with
`create_method(name, config_mapping)` (in an isolated worker process, `i2pbench.isolation`), calls
`fit(train_samples, fit_config, workdir)` once per distinct training set when `needs_training` is set
(training samples carry their GT: training may use it); every predicting worker then builds a fresh
instance, calls `load(workdir)` and `predict(view, prior)` for each test sample. `view` is a `SampleView`: the image, intrinsics, cloud,
colours and segments, never the GT pose or GT edges (touching those raises `LeakError`), and the image's
depth only when the method declares it in `inputs`. `prior` is the seeded, perturbed pose prior (4x4
T_cam_from_cloud), or None for a method that sets `uses_prior = False` (it then answers once per sample
for every prior level). Config fields marked `metadata={"inference_only": True}` do not change a trained
model: rows that differ only there share one.

Only a method that sets `uses_ground_truth = True` (the `oracle`) is handed the full `Sample`
instead of a view; every result of such a method is marked privileged in the run's outputs.

Methods are found by name through `METHODS` (`i2pbench.registry`): a `Method` subclass in a module of
`methods/`, then the entry-point group `i2pbench.methods`, then `METHODS.register(cls)`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .predictions import Prediction
from .config import from_mapping
from .plugins import METHODS
from .sample import ImageDerived, Sample

# Sample fields a method must not see at prediction time, and why.
HIDDEN_FIELDS = {
    "T_cam_from_cloud": "the ground-truth pose",
    "edges": "the ground-truth heterogeneous edges (made with the GT pose)",
    "overlap": "the image/cloud overlap (computed with the GT pose)",
    "source": "the raw files used, which include the raw pose files",
}
# Inputs a method sees only when it declares them in `Method.inputs`.
OPTIONAL_INPUTS = {
    "depth": "the image's own depth map: an image-to-point-cloud method gets an image and a cloud, so a method that reads depth is RGB-D and its rows say so",
    "segments": "seg2d and seg3d are required: a run on data without them stops before any work",
}
VIEW_FIELDS = ("sample_id", "dataset", "scene", "sequence", "frame", "split", "image", "depth", "depth_scale", "intrinsics", "points", "colors", "seg2d", "seg3d")


class LeakError(AttributeError):
    """A method tried to read ground truth it must not see at prediction time."""


class MissingPrediction(LookupError):
    """A method has no answer for this sample (recorded as status `missing`, a failed registration)."""


def _read_only(array: np.ndarray | None) -> np.ndarray | None:
    if array is None:
        return None
    view = array.view()
    view.flags.writeable = False
    return view


def view_fields(sample: Sample, inputs: frozenset[str] | set[str]) -> dict[str, Any]:
    """What a method declaring `inputs` may see of a sample, as plain values (`VIEW_FIELDS`): the image's
    depth only when it declares `depth`; never the GT pose, edges, overlap or raw files."""
    fields = {name: getattr(sample, name) for name in VIEW_FIELDS}
    if "depth" not in inputs:
        fields["depth"] = None
    return fields


class SampleView(ImageDerived):
    """What a method may see of a test sample: read-only arrays, no ground truth.

    Attributes: sample_id, dataset, scene, sequence, frame, split, image (HxWx3 uint8), depth (HxW
    uint16; None unless the method declares the `depth` input), depth_scale, depth_m (float32 metres or
    None), intrinsics (3x3), points (Nx3 float32), colors (Nx3 uint8), seg2d (HxW uint16 or None), seg3d
    (N int32 or None), width, height. Reading `T_cam_from_cloud`, `edges`, `overlap` or `source` raises
    LeakError. Built from `view_fields` (values, never the sample itself).
    """

    __slots__ = VIEW_FIELDS

    def __init__(self, fields: dict[str, Any]):
        for name in VIEW_FIELDS:
            value = fields[name]
            object.__setattr__(self, name, _read_only(value) if isinstance(value, np.ndarray) else value)

    def __getattr__(self, name: str) -> Any:
        if name in HIDDEN_FIELDS:
            raise LeakError(f"{self.sample_id}: a method may not read '{name}' at prediction time ({HIDDEN_FIELDS[name]})")
        raise AttributeError(f"SampleView has no attribute '{name}'")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("SampleView is read-only")

    def __reduce__(self):
        raise TypeError("SampleView cannot be pickled")


def synchronize(device: str) -> None:
    """Wait for the device's queued work, so that wall-clock timings include it (a no-op on the CPU)."""
    if device.startswith("cuda"):
        import torch

        torch.cuda.synchronize(device)


@dataclass
class NoConfig:
    """The config of a method without options."""


@dataclass(frozen=True)
class FitConfig:
    """Run-level settings handed to `Method.fit`: the protocol cell, the global seed, the torch device,
    and `init_from`, the folder of a trained model to start from (a fine-tuning cell; None = train from
    scratch)."""

    protocol: str
    cell: str
    seed: int = 0
    device: str = "cpu"
    init_from: Path | None = None


class Method:
    """Base class of registration methods (see the module docstring for the contract)."""

    name: ClassVar[str] = ""
    Config: ClassVar[type] = NoConfig
    uses_ground_truth: ClassVar[bool] = False
    needs_training: ClassVar[bool] = False
    inputs: ClassVar[frozenset[str]] = frozenset()  # optional inputs it reads: see OPTIONAL_INPUTS
    uses_prior: ClassVar[bool] = True  # False: `predict` gets prior=None, and one answer per sample serves every prior level

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        unknown = sorted(set(cls.inputs) - set(OPTIONAL_INPUTS))
        if unknown:
            raise TypeError(f"{cls.__qualname__}.inputs: unknown input(s) {unknown}; the optional inputs are {sorted(OPTIONAL_INPUTS)}")

    def __init__(self, config: Any = None, device: str = "cpu"):
        self.config = self.Config() if config is None else config
        self.device = device

    def fit(self, train_samples: Iterable[Sample], config: FitConfig, workdir: Path) -> None:
        """Train on the cell's training samples (with GT) and save what `load` needs under `workdir`."""

    def load(self, workdir: Path) -> None:
        """Restore what `fit` saved under `workdir` (called on the fresh instance of each predicting worker)."""

    def sandbox_reads(self) -> tuple[Path, ...]:
        """Files or folders beyond its own package and model that the method reads in its worker (e.g. an
        input file named in its config): its sandbox grants them read-only. Never the data root, the RUN
        folder or the model store (the run refuses those)."""
        return ()

    def sandbox_writes(self) -> tuple[Path, ...]:
        """Files beyond its private folder that the method writes in its worker (e.g. a log named in its
        config): its sandbox grants them (a missing one is first created empty by the runner). The same
        paths as `sandbox_reads` are refused."""
        return ()

    def fingerprint(self) -> dict[str, Any]:
        """Anything beyond the config that decides the results (e.g. an input file's hash); it is part
        of every job's config hash."""
        return {}

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        """Correspondences (and optionally a pose) for one test sample, given the pose prior."""
        raise NotImplementedError


def create_method(name: str, config: Mapping[str, Any] | None = None) -> Method:
    """An instance of method `name` with its Config built strictly from `config`."""
    cls = METHODS.get(name)
    return cls(from_mapping(cls.Config, config, f"config of method '{name}'"))
