"""The benchmark runner: protocols, jobs, resume, failures, leaks and the RUN layout, on tiny toy data."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.evaluate import RESULT_COLUMNS
from i2pbench.geometry import transform
from i2pbench.errors import ConfigError, ProtocolError, RunConfigError
from i2pbench.executor import ExecutorConfig
from i2pbench.method import METHODS, Method, Prediction
from i2pbench.predictions import read_predictions, write_predictions
from i2pbench.protocol import load_protocol, shipped_protocols
from i2pbench.reader import SampleReader
from i2pbench.runner import run_benchmark
from i2pbench.store import DatasetWriter
from i2pbench.toy import toy_sample

N_TEST = 3  # test samples per scene


def write_toy(root: Path, dataset: str = "toy", pairing: str = "fragment", identity_gt: bool = False) -> Path:
    writer = DatasetWriter(root, dataset, "tests", "1", {"pairing": pairing})
    for k, scene in enumerate(("a", "b")):
        with writer.scene(scene) as sw:
            for frame in range(N_TEST + 1):
                s = toy_sample(10 * k + frame, dataset=dataset, scene=scene, frame=frame, split="train" if frame == N_TEST else "test", width=160, height=120)
                if identity_gt:  # the `single` pairing: the cloud in the camera frame
                    s.points = transform(s.T_cam_from_cloud, s.points.astype(np.float64)).astype(np.float32)
                    s.T_cam_from_cloud = np.eye(4)
                sw.add(s)
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_toy(tmp_path_factory.mktemp("data"))


def protocol_file(path: Path, rotation=10.0, translation=0.2, extra="", sweep="") -> Path:
    path.write_text(
        f"""
name = "toy"
[evaluation]
rr_threshold = 0.05
bootstrap_samples = 0
[prior]
rotation_deg = {rotation}
translation_m = {translation}
{sweep}
{extra}
[[cells]]
name = "A"
train = [{{ dataset = "toy", scenes = ["a"], splits = ["train"] }}]
test = [{{ dataset = "toy", scene = "b", label = "A->B" }}]
[[cells]]
name = "B"
train = [{{ dataset = "toy", scenes = ["b"], splits = ["train"] }}]
test = [{{ dataset = "toy", scene = "a", label = "B->A" }}]
"""
    )
    return path


def run(tmp_path, data, methods, name="run", configs=None, **proto):
    protocol = load_protocol(protocol_file(tmp_path / f"{name}.toml", **proto))
    return run_benchmark(protocol, data, tmp_path / name, methods, configs or {})


@dataclass(frozen=True)
class CounterConfig:
    counter: str = ""  # a file that gets one line per call (methods run in isolated worker processes)


def count(config: CounterConfig, what: str) -> None:
    if config.counter:
        with open(config.counter, "a") as handle:
            handle.write(what + "\n")


def counted(path: Path, what: str = "predict") -> int:
    return path.read_text().split().count(what) if path.exists() else 0


class CountingMethod(Method):
    """A method that counts its calls in the file its config's `counter` names (granted to its sandbox)."""

    def sandbox_writes(self):
        return (Path(self.config.counter),) if self.config.counter else ()


class Counting(CountingMethod):
    """Counts predict calls in its counter file."""

    name = "counting"
    Config = CounterConfig

    def predict(self, view, prior):
        count(self.config, "predict")
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior, timings={"match": 0.125})


class Peeking(Method):
    name = "peeking"

    def predict(self, view, prior):
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=view.T_cam_from_cloud)


class CrashOnOne(Method):
    name = "crash-on-one"

    def predict(self, view, prior):
        if view.sample_id.endswith("/1"):
            raise RuntimeError("boom on frame 1")
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior)


class Trained(CountingMethod):
    """Learns a constant from its training samples and answers the prior; counts fits and loads."""

    name = "trained"
    Config = CounterConfig
    needs_training = True

    def fit(self, train_samples, config, workdir):
        count(self.config, f"fit:{len(train_samples)}")
        (workdir / "model.json").write_text(json.dumps({"n": len(list(train_samples)), "cell": config.cell}))

    def load(self, workdir):
        count(self.config, "load")
        self.n = json.loads((workdir / "model.json").read_text())["n"]

    def predict(self, view, prior):
        assert self.n == 1
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior)


class PriorFree(CountingMethod):
    """Ignores the prior (declares it): answers an arbitrary fixed pose, counting its calls."""

    name = "prior-free"
    Config = CounterConfig
    uses_prior = False

    def predict(self, view, prior):
        count(self.config, f"prior:{prior is None}")
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=np.eye(4))


for cls in (Counting, Peeking, CrashOnOne, Trained, PriorFree):
    METHODS.register(cls)


# ---------------------------------------------------------------- metric checks through the runner


def test_oracle_without_noise_scores_one(tmp_path, data):
    result = run(tmp_path, data, ["oracle"], configs={"oracle": {"pixel_noise_px": 0.0, "outlier_ratio": 0.0}})
    assert len(result.results) == 2 * N_TEST
    assert (result.results["IR"] == 1.0).all() and (result.results["RR"] == 1.0).all()
    cell = result.summary["methods"]["oracle"]["cells"]["A"]
    assert cell["overall"]["IR"] == 1.0 and cell["overall"]["RR"] == 1.0
    assert result.summary["methods"]["oracle"]["uses_ground_truth"] and result.results["privileged"].all()


def test_oracle_half_outliers(tmp_path, data):
    result = run(tmp_path, data, ["oracle"], extra="[methods.oracle]\noutlier_ratio = 0.5")  # protocol default
    assert result.summary["methods"]["oracle"]["config"]["outlier_ratio"] == 0.5
    for cell in ("A", "B"):
        assert abs(result.summary["methods"]["oracle"]["cells"][cell]["overall"]["IR"] - 0.5) < 0.05


def test_identity_prior_and_the_leak_flag(tmp_path, data):
    exact = run(tmp_path, data, ["identity-prior"], name="zero", rotation=0.0, translation=0.0)
    assert (exact.results["RR"] == 1.0).all()
    assert exact.summary["leaking"] and "zero noise" in exact.summary["leak_reasons"][0]
    noisy = run(tmp_path, data, ["identity-prior"], name="noisy", rotation=10.0, translation=0.2)
    rr = noisy.summary["methods"]["identity-prior"]["cells"]["A"]["overall"]["RR"]
    assert rr < 1.0 and not noisy.summary["leaking"]
    assert (noisy.results["RMSE"] > 0.05).all()


def test_near_identity_ground_truth_is_flagged(tmp_path):
    data = write_toy(tmp_path / "single", pairing="single", identity_gt=True)
    noisy = run(tmp_path, data, ["identity-prior"], name="noisy")
    assert not noisy.summary["leaking"] and "within 1 deg and 1 cm of the identity" in noisy.summary["warnings"][0]
    assert noisy.results["gt_near_identity"].all()


# ---------------------------------------------------------------- failures are recorded, the run goes on


def test_peeking_and_crashing_methods_are_recorded(tmp_path, data):
    result = run(tmp_path, data, ["peeking", "crash-on-one", "identity-prior"])
    rows = result.results
    peek = rows[rows["method"] == "peeking"]
    assert (peek["status"] == "method_error").all() and peek["message"].str.startswith("LeakError").all()
    assert peek["message"].str.contains("T_cam_from_cloud").all() and (peek["RR"] == 0).all()
    crash = rows[rows["method"] == "crash-on-one"].set_index("sample_id")
    assert crash.loc["toy/a/seq-01/1", "message"] == "RuntimeError: boom on frame 1"
    assert (crash.drop(index=["toy/a/seq-01/1", "toy/b/seq-01/1"])["status"] == "ok").all()
    assert (rows[rows["method"] == "identity-prior"]["status"] == "ok").all()
    failures = result.summary["failures"]
    assert failures["count"] == 2 * N_TEST + 2
    assert failures["by_method_cell"]["crash-on-one"] == {"A": 1, "B": 1}
    assert any(f["message"] == "RuntimeError: boom on frame 1" for f in failures["listed"])


# ---------------------------------------------------------------- resume and config changes


def test_resume_skips_finished_jobs(tmp_path, data):
    counter = tmp_path / "calls"
    configs = {"counting": {"counter": str(counter)}}
    first = run(tmp_path, data, ["counting"], configs=configs)
    assert counted(counter) == 2 * N_TEST and first.jobs_run == 2
    again = run(tmp_path, data, ["counting"], configs=configs)
    assert counted(counter) == 2 * N_TEST and again.jobs_run == 0 and again.jobs_skipped == 2
    timing = [c for c in first.results.columns if c.startswith("time_") or c == "runtime_s"]
    pd.testing.assert_frame_equal(first.results.drop(columns=timing), again.results.drop(columns=timing))
    job = first.results["job"].iloc[0]
    for f in (tmp_path / "run" / "jobs" / job).iterdir():
        f.unlink()
    third = run(tmp_path, data, ["counting"], configs=configs)
    assert third.jobs_run == 1 and counted(counter) == 3 * N_TEST
    assert (first.results["time_match_s"] == 0.125).all()


def test_changed_config_needs_overwrite(tmp_path, data):
    counter = {"counter": str(tmp_path / "calls")}
    run(tmp_path, data, ["counting", "oracle"], configs={"counting": counter})
    with pytest.raises(RunConfigError, match="outlier_ratio: 0.2 -> 0.5"):
        run(tmp_path, data, ["counting", "oracle"], configs={"counting": counter, "oracle": {"outlier_ratio": 0.5}})
    protocol = load_protocol(tmp_path / "run.toml")
    result = run_benchmark(protocol, data, tmp_path / "run", ["counting", "oracle"], {"counting": counter, "oracle": {"outlier_ratio": 0.5}}, overwrite=True)
    assert result.jobs_run == 2 and result.jobs_skipped == 2  # only the oracle's jobs changed
    assert counted(tmp_path / "calls") == 2 * N_TEST
    assert len(list((tmp_path / "run" / "jobs").iterdir())) == 4  # the old oracle jobs were removed
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    assert stored["resolved"]["methods"]["oracle"]["config"]["outlier_ratio"] == 0.5
    assert {"numpy", "torch", "opencv", "i2pbench"} <= set(stored["versions"])


def test_training_runs_once_per_training_set(tmp_path, data):
    log = tmp_path / "calls"
    configs = {"trained": {"counter": str(log)}}
    result = run(tmp_path, data, ["trained"], configs=configs)
    assert counted(log, "fit:1") == 2 and result.fits_run == 2  # cells A and B train on a and b
    models = list((tmp_path / "run" / "models" / "trained").iterdir())
    assert len(models) == 2 and all((m / "fit.json").exists() and (m / "model.json").exists() for m in models)
    (tmp_path / "run" / "results.parquet").unlink()
    for job in (tmp_path / "run" / "jobs").iterdir():
        (job / "predictions.parquet").unlink()
    again = run(tmp_path, data, ["trained"], configs=configs)
    assert counted(log, "fit:1") == 2 and again.fits_skipped == 2 and counted(log, "load") == 4
    done = CliRunner().invoke(app, ["train", "--protocol", str(tmp_path / "run.toml"), "--methods", "trained", "--data", str(data), "--out", str(tmp_path / "t"), "--set", f"trained.counter={log}", "--no-progress"])
    assert done.exit_code == 0, done.output
    assert counted(log, "fit:1") == 4 and "2 trained" in done.output
    assert len(list((tmp_path / "t" / "models" / "trained").glob("*/fit.json"))) == 2 and not (tmp_path / "t" / "results.parquet").exists()


# ---------------------------------------------------------------- outputs


def test_run_layout_and_prior_sweep(tmp_path, data):
    run(tmp_path, data, ["identity-prior", "oracle"], sweep="sweep = [[0.0, 0.0], [10.0, 0.2]]")
    rows = pd.read_parquet(tmp_path / "run" / "results.parquet")
    assert set(RESULT_COLUMNS) <= set(rows.columns)
    assert {"method", "cell", "test", "runtime_s", "time_predict_s", "time_pose_s", "prior_rotation_deg", "prior_level", "privileged"} <= set(rows.columns)
    assert len(rows) == 2 * 2 * N_TEST * 2  # methods x cells x samples x prior levels (the main level is in the sweep)
    oracle = rows[(rows["method"] == "oracle") & (rows["prior_level"] == "main")]
    assert (oracle["time_pose_s"] > 0).all() and np.allclose(oracle["runtime_s"], oracle["time_predict_s"] + oracle["time_pose_s"])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    cell = summary["methods"]["identity-prior"]["cells"]["A"]
    assert set(cell) >= {"overall", "datasets", "scenes", "tests", "runtime"}
    assert cell["scenes"]["toy/b"]["label"] == "A->B" and cell["tests"][0]["label"] == "A->B"
    assert "RR" in summary["definitions"] and summary["protocol"]["name"] == "toy"
    levels = summary["prior_sweep"]["identity-prior"]["A"]
    assert [(lv["rotation_deg"], lv["main"]) for lv in levels] == [(0.0, False), (10.0, True)]
    assert levels[0]["overall"]["RR"] == 1.0 and levels[1]["overall"]["RR"] < 1.0
    stored = read_predictions(tmp_path / "run" / "jobs" / oracle["job"].iloc[0] / "predictions.parquet")
    first = oracle.iloc[0]
    assert set(stored) == set(oracle.loc[oracle["job"] == first["job"], "sample_id"])
    assert stored[first["sample_id"]].pixels.shape == (first["n_corr"], 2) and stored[first["sample_id"]].timings["predict"] > 0


def test_process_executor_matches_local(tmp_path, data):
    protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
    local = run_benchmark(protocol, data, tmp_path / "local", ["identity-prior", "oracle"])
    pooled = run_benchmark(protocol, data, tmp_path / "pooled", ["identity-prior", "oracle"], executor=ExecutorConfig("process", 2))
    metrics = ["method", "cell", "sample_id", "IR", "RR", "RMSE", "RRE", "RTE", "status"]
    pd.testing.assert_frame_equal(local.results[metrics], pooled.results[metrics])


# ---------------------------------------------------------------- protocol files


def test_shipped_protocols_load():
    names = shipped_protocols()
    assert {"7scenes-cross-scene", "cross-dataset", "kitti-finetune", "rgbdv2-standard", "ablation-office", "demo"} <= set(names)
    table1 = load_protocol("7scenes-cross-scene")
    assert [c.name for c in table1.cells] == ["C", "O", "K"] and table1.evaluation.rr_threshold == 0.025
    assert [t.label for t in table1.cells[0].test] == ["C->F", "C->H", "C->O", "C->P", "C->K", "C->S"]
    cross = load_protocol("cross-dataset")
    assert cross.evaluation.rr_threshold_for("rgbdv2") == 0.10 and cross.evaluation.rr_threshold_for("scannet") == 0.05 and cross.evaluation.rr_threshold_for("rgbd-folder") == 0.05
    demo = load_protocol("demo")
    assert (demo.prior.rotation_deg, demo.prior.translation_m, demo.evaluation.rr_threshold) == (5.0, 0.1, 0.05)


@pytest.mark.parametrize(
    "extra, message",
    [
        ("[samples]\nmax_per_scen = 3", "unknown key 'samples.max_per_scen'"),
        ("[samples]\nmax_per_scene = -1", "sample caps must be >= 0"),
        ('[methods]\noracle = 3', r"\[methods.oracle\] must be a table"),
    ],
)
def test_bad_protocol_names_file_and_key(tmp_path, extra, message):
    path = protocol_file(tmp_path / "bad.toml", extra=extra)
    with pytest.raises(ProtocolError, match=message) as info:
        load_protocol(path)
    assert str(path) in str(info.value)


def test_bad_protocol_syntax_and_values(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = 'x'\n[[cells]\n")
    with pytest.raises(ProtocolError, match="broken.toml: not valid TOML"):
        load_protocol(path)
    path.write_text(protocol_file(tmp_path / "ok.toml").read_text().replace("rr_threshold = 0.05", "rr_threshold = -1.0"))
    with pytest.raises(ProtocolError, match="broken.toml.*rr_threshold must be positive"):
        load_protocol(path)
    path.write_text(protocol_file(tmp_path / "ok.toml").read_text().replace('splits = ["train"]', 'splits = ["training"]'))
    with pytest.raises(ProtocolError, match=r"broken.toml in 'cells\[0\].train\[0\]'.*splits"):
        load_protocol(path)
    with pytest.raises(ProtocolError, match="unknown protocol 'no-such'.*7scenes-cross-scene"):
        load_protocol("no-such")


# ---------------------------------------------------------------- command line


def test_cli_run(tmp_path, data):
    path = protocol_file(tmp_path / "p.toml")
    cli = CliRunner()
    args = ["run", "--protocol", str(path), "--methods", "identity-prior,oracle", "--data", str(data), "--out", str(tmp_path / "run"), "--no-progress"]
    done = cli.invoke(app, args + ["--max-samples", "2", "--prior-noise", "0,0"])
    assert done.exit_code == 0, done.output
    assert "oracle (GT oracle)" in done.output and "LEAKING PROTOCOL" in done.output
    assert len(pd.read_parquet(tmp_path / "run" / "results.parquet")) == 2 * 2 * 2
    refused = cli.invoke(app, args + ["--max-samples", "1"])
    assert refused.exit_code == 2 and "max_per_scene: 2 -> 1" in refused.output
    bad = cli.invoke(app, args + ["--set", "oracle.outliers=0.1", "--overwrite"])
    assert bad.exit_code == 2 and "unknown key 'outliers'" in bad.output


def test_expanded_test_sets_take_templated_labels(tmp_path, data):
    text = protocol_file(tmp_path / "p.toml").read_text()
    path = tmp_path / "expanded.toml"
    path.write_text(text.replace('test = [{ dataset = "toy", scene = "b", label = "A->B" }]', 'test = [{ dataset = "toy", label = "T-{n}" }, { dataset = "absent" }]'))
    result = run_benchmark(load_protocol(path), data, tmp_path / "run", ["identity-prior"])
    assert [t["label"] for t in result.summary["methods"]["identity-prior"]["cells"]["A"]["tests"]] == ["T-1", "T-2"]
    assert result.summary["protocol"]["missing_tests"] == [{"cell": "A", "dataset": "absent", "scene": "*", "splits": "test"}]
    path.write_text(text.replace('scene = "b", label = "A->B"', 'label = "A->B"'))
    with pytest.raises(ProtocolError, match=r"must contain \{n\} or \{scene\}"):
        load_protocol(path)


def test_prior_noise_is_in_metres_on_rescaled_clouds(tmp_path):
    """A cloud stored at 4x scale (KITTI --max-depth-scale) gets the same metric prior error as at 1x."""
    root = tmp_path / "scaled"
    for scale, dataset in ((1.0, "toy"), (4.0, "toy4")):
        writer = DatasetWriter(root, dataset, "tests", "1", {})
        for scene in ("a", "b"):
            with writer.scene(scene) as sw:
                for frame in range(2):
                    s = toy_sample(frame, dataset=dataset, scene=scene, frame=frame, split="test", width=160, height=120)
                    s.points = s.points * np.float32(scale)
                    s.T_cam_from_cloud = s.T_cam_from_cloud.copy()
                    s.T_cam_from_cloud[:3, 3] *= scale
                    s.source = {"cloud_scale": scale}
                    sw.add(s)
    rte = {}
    for dataset in ("toy", "toy4"):
        text = protocol_file(tmp_path / f"{dataset}.toml", rotation=0.0, translation=0.2).read_text().replace('"toy"', f'"{dataset}"')
        (tmp_path / f"{dataset}.toml").write_text(text.replace("rr_threshold = 0.05", "rr_threshold = 0.5"))
        result = run_benchmark(load_protocol(tmp_path / f"{dataset}.toml"), root, tmp_path / f"run-{dataset}", ["identity-prior"], {})
        rte[dataset] = result.results.loc[result.results["prior_level"] == "main", "RTE"].to_numpy()
    assert np.allclose(rte["toy"], 0.2) and np.allclose(rte["toy4"], 0.2)


@dataclass(frozen=True)
class FineTuneConfig:
    epochs: int = 1
    counter: str = ""


class FineTuned(CountingMethod):
    """Writes what it started from and its epochs into its model."""

    name = "fine-tuned"
    Config = FineTuneConfig
    needs_training = True

    def fit(self, train_samples, config, workdir):
        start = json.loads((config.init_from / "model.json").read_text()) if config.init_from else None
        (workdir / "model.json").write_text(json.dumps({"cell": config.cell, "epochs": self.config.epochs, "start": start}))

    def load(self, workdir):
        self.model = json.loads((workdir / "model.json").read_text())

    def predict(self, view, prior):
        count(CounterConfig(self.config.counter), json.dumps(self.model, sort_keys=True).replace(" ", ""))
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior)


METHODS.register(FineTuned)


def test_a_fine_tune_cell_starts_from_the_named_cells_model_with_its_own_epochs(tmp_path, data):
    text = protocol_file(tmp_path / "p.toml").read_text()
    text = text.replace('name = "B"\n', 'name = "B"\ninit_from = "A"\nmethods = { fine-tuned = { epochs = 3 } }\n')
    (tmp_path / "p.toml").write_text(text)
    log = tmp_path / "calls"
    result = run_benchmark(load_protocol(tmp_path / "p.toml"), data, tmp_path / "run", ["fine-tuned"], {"fine-tuned": {"counter": str(log)}})
    assert result.fits_run == 2
    answers = {json.dumps(json.loads(line), sort_keys=True) for line in log.read_text().split()}
    assert answers == {
        json.dumps({"cell": "A", "epochs": 1, "start": None}, sort_keys=True),
        json.dumps({"cell": "B", "epochs": 3, "start": {"cell": "A", "epochs": 1, "start": None}}, sort_keys=True),
    }
    with pytest.raises(ProtocolError, match="init_from 'Z' is not a cell"):
        (tmp_path / "bad.toml").write_text(text.replace('init_from = "A"', 'init_from = "Z"'))
        load_protocol(tmp_path / "bad.toml")


def test_rows_and_cells_take_their_data_from_named_variants(tmp_path, data):
    other = write_toy(tmp_path / "other", dataset="toy")
    text = protocol_file(tmp_path / "p.toml").read_text() + '\n[variants.on-other]\nmethod = "identity-prior"\ndata = "other"\n'
    (tmp_path / "p.toml").write_text(text)
    protocol = load_protocol(tmp_path / "p.toml")
    result = run_benchmark(protocol, {"default": data, "other": other}, tmp_path / "run", ["identity-prior", "on-other"])
    rows = result.results
    assert len(rows[rows["method"] == "on-other"]) == len(rows[rows["method"] == "identity-prior"]) == 2 * N_TEST
    jobs = {json.loads(p.read_text())["data"] for p in (tmp_path / "run" / "jobs").glob("*/job.json")}
    assert jobs == {str(data.resolve()), str(other.resolve())}
    with pytest.raises(ConfigError, match="no data variant 'other'"):
        run_benchmark(protocol, data, tmp_path / "run2", ["on-other"])


def test_a_relative_predictions_path_is_found_by_the_isolated_worker(tmp_path, data, monkeypatch):
    # the worker runs in a scratch folder: the runner resolves the path against its own working directory
    samples = list(SampleReader(data))
    write_predictions(tmp_path / "pred.parquet", [Prediction(s.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=s.T_cam_from_cloud) for s in samples])
    monkeypatch.chdir(tmp_path)
    result = run(tmp_path, data, ["predictions"], configs={"predictions": {"path": "pred.parquet"}})
    assert (result.results["status"] == "ok").all() and (result.results["RR"] == 1.0).all()
    assert result.summary["methods"]["predictions"]["config"]["path"] == str(tmp_path / "pred.parquet")


def test_a_method_that_ignores_the_prior_answers_once_for_every_prior_level(tmp_path, data):
    log = tmp_path / "calls"
    result = run(tmp_path, data, ["prior-free", "identity-prior"], configs={"prior-free": {"counter": str(log)}}, sweep="sweep = [[0.0, 0.0], [2.0, 0.05]]")
    assert counted(log, "prior:True") == 2 * N_TEST  # 3 prior levels, one call per sample, and no prior handed over
    rows = result.results[result.results["method"] == "prior-free"]
    assert len(rows) == 3 * 2 * N_TEST and rows.groupby("sample_id")["RMSE"].nunique().max() == 1
    assert len(rows["job"].unique()) == 2 and len(result.results.loc[result.results["method"] == "identity-prior", "job"].unique()) == 6
    assert result.jobs_run == 2 + 6 and result.jobs_skipped == 0  # jobs count once, not once per prior level
    score = CliRunner().invoke(app, ["score", str(tmp_path / "run"), "--rr-threshold", "0.3"])
    assert score.exit_code == 0, score.output


@dataclass(frozen=True)
class InferenceConfig:
    counter: str = ""
    topk: int = field(default=0, metadata={"inference_only": True})


class TrainedWithTopk(Trained):
    """Trained, with an inference-only field."""

    name = "trained-topk"
    Config = InferenceConfig


METHODS.register(TrainedWithTopk)


def test_rows_that_differ_in_inference_only_fields_share_one_trained_model(tmp_path, data):
    log = tmp_path / "calls"
    rows = [("trained-topk", None, {"counter": str(log)}), ("trained-top5", "trained-topk", {"counter": str(log), "topk": 5})]
    result = run_benchmark(load_protocol(protocol_file(tmp_path / "p.toml")), data, tmp_path / "run", rows)
    assert result.fits_run == 2 and counted(log, "fit:1") == 2  # one model per cell, not per row
    assert set(result.results["method"]) == {"trained-topk", "trained-top5"} and (result.results["status"] == "ok").all()
    changed = run_benchmark(load_protocol(protocol_file(tmp_path / "p.toml")), data, tmp_path / "run", [rows[0], ("trained-top9", "trained-topk", {"counter": str(log), "topk": 9})], overwrite=True)
    assert changed.fits_run == 0 and changed.fits_skipped == 2 and counted(log, "fit:1") == 2  # a new inference-only value reuses them
