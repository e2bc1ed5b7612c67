"""Executing the jobs of a benchmark plan: training a method (`execute_fit`) and predicting one test scene at
one prior level (`execute_job`). Both are module-level so any executor back end can run them.

A prediction job reads its test samples, draws each sample's pose prior (`prior_for`), hands the method
only `view_fields` of the sample and the prior, and stores every answer, or the reason there is none
(`method_error`, `missing`, `timeout`), in the predictions-file format with timings
(RUN/jobs/<key>/predictions.parquet). Scoring is a separate stage (`i2pbench.scoring`).

Methods run isolated (`i2pbench.isolation`), in a sandbox where the kernel has Landlock (`i2pbench.sandbox`), unless the job says otherwise (the debugging option
`--in-process`, whose rows are marked) or the method reads the GT on purpose (`uses_ground_truth`: the
oracle, whose rows are marked privileged).
"""

from __future__ import annotations

import atexit
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FormatError
from .geometry import perturb_pose, seed_for
from .isolation import IsolatedMethod, MethodFailure, Zygote
from .method import FitConfig, Method, MissingPrediction, SampleView, synchronize, view_fields
from .metrics import metric_scale
from .predictions import Prediction, write_predictions
from .protocol import PriorNoise
from .reader import SampleReader
from .runfiles import JOB_SPEC, PREDICTIONS
from .runplan import FitJob, Job, TrainSamples
from .sample import Sample
from .store import write_json_atomic

FIT_DONE = "fit.json"


def prior_for(sample: Sample, level: PriorNoise, seed: int) -> np.ndarray:
    """The pose prior of a sample at a noise level: the GT pose moved by exactly `level` (rotation about a
    random axis, translation in metres along a random direction), the randomness seeded by the protocol
    seed, the sample id, the level and a hash of the GT pose itself, so it is reproducible bit for bit but
    cannot be computed (and so undone) without the answer."""
    gt = np.ascontiguousarray(sample.T_cam_from_cloud, np.float64)
    secret = hashlib.sha256(gt.tobytes()).hexdigest()
    rng = np.random.default_rng(seed_for(f"{sample.sample_id}:{level.key}:{secret}", seed))
    # The noise is in metres; a rescaled cloud (KITTI --max-depth-scale) has other units.
    return perturb_pose(gt, level.rotation_deg, level.translation_m / metric_scale(sample), rng)


# ---------------------------------------------------------------- per-process isolation state

_ZYGOTE: tuple[tuple, Zygote] | None = None
_WORKER: tuple[str, IsolatedMethod] | None = None


def _zygote(preload: tuple[str, ...], hidden: tuple[str, ...]) -> Zygote:
    """This process's zygote for a run's modules and hidden paths (replaced when another run needs others)."""
    global _ZYGOTE
    key = (preload, hidden)
    if _ZYGOTE is not None and _ZYGOTE[0] != key:
        _shutdown()
    if _ZYGOTE is None:
        _ZYGOTE = (key, Zygote(preload, hidden))
    return _ZYGOTE[1]


def _isolated(job: Job) -> IsolatedMethod:
    """The isolated worker for a job: reused by the next jobs of the same method row (class, config and
    fingerprint), model, device and prior level (so a worker never sees one sample at two prior levels),
    replaced otherwise."""
    global _WORKER
    zygote = _zygote(job.preload, job.confinement.hidden)
    key = json.dumps([job.method.describe(), job.model_dir, job.device, job.prior.key if job.method.uses_prior else None], sort_keys=True, default=str)
    if _WORKER is not None and _WORKER[0] == key:
        return _WORKER[1]
    if _WORKER is not None:
        _WORKER[1].close()
    worker = IsolatedMethod(zygote, job.method.describe(), job.device, job.model_dir, job.confinement)
    _WORKER = (key, worker)
    return worker


@atexit.register
def _shutdown() -> None:
    global _WORKER, _ZYGOTE
    if _WORKER is not None:
        _WORKER[1].close()
        _WORKER = None
    if _ZYGOTE is not None:
        _ZYGOTE[1].close()
        _ZYGOTE = None


# ---------------------------------------------------------------- prediction jobs


def _failed(sample: Sample, status: str, message: str) -> Prediction:
    return Prediction(sample.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), status=status, message=message)


def _answer(prediction: Prediction, sample: Sample, seconds: float, timings: dict[str, float]) -> Prediction:
    """The stored answer: the method's prediction with the runner's timings added (its own stages first;
    `predict` = the method's wall time); `runtime_s` the method's seconds unless it stated its own."""
    if prediction.sample_id != sample.sample_id:
        return _failed(sample, "method_error", f"predict answered sample {prediction.sample_id!r} for {sample.sample_id!r}")
    prediction.timings = {**prediction.timings, **timings, "predict": seconds}
    if prediction.runtime_s is None:
        prediction.runtime_s = seconds
    return prediction


def _predict_in_process(method: Method, sample: Sample, prior: np.ndarray) -> Prediction:
    subject = sample if method.uses_ground_truth else SampleView(view_fields(sample, method.inputs))
    start = time.perf_counter()
    try:
        prediction = method.predict(subject, prior)
        synchronize(method.device)
    except MissingPrediction as exc:
        return _failed(sample, "missing", f"MissingPrediction: {exc}")  # as an isolated worker reports it
    except (Exception, SystemExit) as exc:  # any failure inside the method is that sample's failed registration (Ctrl-C still stops)
        return _failed(sample, "method_error", f"{type(exc).__name__}: {exc}")
    seconds = time.perf_counter() - start
    if not isinstance(prediction, Prediction):
        return _failed(sample, "method_error", f"predict returned {type(prediction).__name__}, expected an i2pbench.method.Prediction")
    return _answer(prediction, sample, seconds, {})


def _predict_isolated(worker: IsolatedMethod, job: Job, sample: Sample, prior: np.ndarray) -> Prediction:
    fields = view_fields(sample, job.method.cls.inputs)
    warmup = worker.fresh or worker.conn is None
    start = time.perf_counter()
    try:
        prediction, seconds = worker.predict(fields, prior, job.time_limit_s)
    except MethodFailure as exc:
        status = "missing" if exc.kind == "method_error" and str(exc).startswith("MissingPrediction:") else exc.kind
        return _failed(sample, status, str(exc))
    worker.fresh = False
    extra = {"transfer": time.perf_counter() - start - seconds}
    if warmup:
        extra["warmup"] = seconds
    return _answer(prediction, sample, seconds, extra)


def execute_job(job: Job) -> str:
    """Predict every test sample of the job and write its predictions file atomically, then job.json."""
    reader = SampleReader(job.data, datasets=[job.test.dataset], scenes=[job.test.scene], sample_ids=list(job.test.sample_ids))
    in_process = None if job.isolated and not job.method.uses_ground_truth else job.method.instantiate(job.device)
    if in_process is not None and job.model_dir is not None:
        in_process.load(Path(job.model_dir))
    worker = None if in_process is not None else _isolated(job)
    predictions = []
    for sample in reader:
        prior = prior_for(sample, job.prior, job.prior_seed) if job.method.uses_prior else None
        if worker is None:
            predictions.append(_predict_in_process(in_process, sample, prior))
        else:
            predictions.append(_predict_isolated(worker, job, sample, prior))
    lost = sorted(set(job.test.sample_ids) - {p.sample_id for p in predictions})
    if lost:
        raise FormatError(f"{job.data}: {len(lost)} sample(s) of {job.test.key} vanished since planning, e.g. {lost[0]}")
    job_dir = Path(job.job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)
    write_predictions(job_dir / PREDICTIONS, predictions, {"job": job.key, "method": job.method.label})
    write_json_atomic(job_dir / JOB_SPEC, job.record())
    return job.key


# ---------------------------------------------------------------- training jobs


def execute_fit(job: FitJob) -> str:
    """Train one method on one training set into its model folder (the store), marked done with fit.json.
    Isolated: the method trains in a (sandboxed) worker that asks for its training samples, and only
    those, over its socket, in a scratch model folder mirrored into the store (so an interrupted training
    resumes from its last mirrored state)."""
    store = Path(job.model_dir)
    store.mkdir(parents=True, exist_ok=True)
    fit_config = FitConfig(protocol=job.protocol, cell=job.cell, seed=job.seed, device=job.device, init_from=None if job.init_model is None else Path(job.init_model))
    start = time.perf_counter()
    samples = TrainSamples(job.data, job.selections)
    if not job.isolated:
        job.method.instantiate(job.device).fit(samples, fit_config, store)
    else:
        worker = IsolatedMethod(_zygote(job.preload, job.confinement.hidden), job.method.describe(), job.device, None, job.confinement)
        try:
            worker.fit(samples, fit_config, store)
        except MethodFailure as exc:
            raise RuntimeError(f"training {job.method.label} for cell '{job.cell}' failed: {exc}") from None
        finally:
            worker.close()
    n_samples = sum(len(ids) for _, _, ids in job.selections)
    record: dict[str, Any] = {"method": job.method.describe(), "cell": job.cell, "n_samples": n_samples, "seconds": time.perf_counter() - start, "device": job.device, "init_from": job.init_model}
    write_json_atomic(store / FIT_DONE, json.loads(json.dumps(record, default=str)))
    return job.key
