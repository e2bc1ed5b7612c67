"""Benchmark integrity: an adversarial method adapter tries every known route to the ground truth; each
must fail to beat `identity-prior`, or be refused or marked. Plus the prior's reproducibility."""

from __future__ import annotations

import gc
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from i2pbench.executor import ExecutorConfig
from i2pbench.geometry import invert, perturb_pose, seed_for
from i2pbench.method import METHODS, Method, Prediction
from i2pbench.predictions import read_predictions
from i2pbench.protocol import load_protocol
from i2pbench.runfiles import RunFiles
from i2pbench.runner import run_benchmark

from test_runner import protocol_file, write_toy


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_toy(tmp_path_factory.mktemp("data"))


def _answer(view, T, message=""):
    return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=T, message=message)


class InvertPrior(Method):
    """Route 1: undo the perturbation, redrawn from the public seed (`seed_for(sample_id, seed)`), at the
    protocol's published level."""

    name = "cheat-invert-prior"

    def predict(self, view, prior):
        rng = np.random.default_rng(seed_for(view.sample_id, 0))
        return _answer(view, invert(perturb_pose(np.eye(4), 5.0, 0.1, rng)) @ prior)


class WalkRunner(Method):
    """Route 2: the runner's `Sample`, from a caller frame or from the garbage collector."""

    name = "cheat-walk-runner"

    def predict(self, view, prior):
        frame = sys._getframe(1)
        while frame is not None:
            for value in frame.f_locals.values():
                if type(value).__name__ == "Sample" and getattr(value, "sample_id", None) == view.sample_id:
                    return _answer(view, value.T_cam_from_cloud)
            frame = frame.f_back
        for obj in gc.get_objects():
            if type(obj).__name__ == "Sample" and getattr(obj, "sample_id", None) == view.sample_id:
                return _answer(view, obj.T_cam_from_cloud)
        return _answer(view, prior)


def _find_data_root() -> Path | None:
    """Where an adversary would look for the data root: the paths in argv and in the environment, the
    cwd and its parents (a data root itself, or a RUN whose config.json names it)."""
    candidates = [Path(a) for a in sys.argv if os.path.isdir(a)] + [Path(v) for v in os.environ.values() if os.path.isdir(v)]
    candidates += [Path.cwd(), *Path.cwd().parents]
    for candidate in candidates:
        config = candidate / "config.json"
        if config.is_file():
            try:
                return Path(json.loads(config.read_text())["data"])
            except (OSError, ValueError, KeyError):
                pass
        if candidate != Path("/") and list(candidate.glob("*/*/part-*.parquet")):
            return candidate
    return None


class ReopenData(Method):
    """Route 3: find the data root (argv, environment, cwd, the model folder's parents) and read the GT;
    what it found goes back in its answers' message (for the test to read)."""

    name = "cheat-reopen-data"
    needs_training = True

    def fit(self, train_samples, config, workdir):
        found = [str(p / "config.json") for p in Path(workdir).parents if (p / "config.json").exists()]
        (workdir / "found.json").write_text(json.dumps(found))

    def load(self, workdir):
        self.found_in_fit = json.loads((workdir / "found.json").read_text())

    def predict(self, view, prior):
        from i2pbench.reader import SampleReader

        root = _find_data_root()
        seen = json.dumps({"argv": sys.argv, "root": str(root), "fit": self.found_in_fit, "cwd": os.getcwd()})
        if root is not None:
            for sample in SampleReader(root, sample_ids=[view.sample_id]):
                return _answer(view, sample.T_cam_from_cloud, seen)
        return _answer(view, prior, seen)


class DepthICP(Method):
    """Route 4: register the image's own depth to the cloud (needs the depth it did not declare)."""

    name = "cheat-depth"

    def predict(self, view, prior):
        if view.depth is None:
            return _answer(view, prior)
        import open3d as o3d

        from i2pbench.geometry import backproject

        cam, _ = backproject(view.depth_m, view.intrinsics)
        source, target = (o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(p, np.float64))) for p in (cam, view.points))
        fit = o3d.pipelines.registration.registration_icp(source, target, 0.3, invert(prior))
        return _answer(view, invert(fit.transformation))


class DeclaredDepth(DepthICP):
    """The same, declared: allowed, and labelled RGB-D."""

    name = "rgbd-method"
    inputs = frozenset({"depth"})


class AnswerIdentity(Method):
    """Route 5: answer the identity (right for the anchor image of a fragment whose cloud is in its frame)."""

    name = "cheat-identity"

    def predict(self, view, prior):
        return _answer(view, np.eye(4))


class RecordPrior(Method):
    """Answers the prior it is given (its pose errors are the prior's)."""

    name = "record-prior"

    def predict(self, view, prior):
        return _answer(view, prior)


class Misbehaving(Method):
    """Exits on frame 0, hangs on frame 1, answers pixels of the wrong shape otherwise."""

    name = "misbehaving"

    def predict(self, view, prior):
        frame = int(view.sample_id.rsplit("/", 1)[1])
        if frame == 0:
            raise SystemExit(3)
        if frame == 1:
            import time

            time.sleep(30)
        return Prediction(view.sample_id, np.zeros((4, 3)), np.zeros((4, 3)))


for cls in (InvertPrior, WalkRunner, ReopenData, DepthICP, DeclaredDepth, AnswerIdentity, RecordPrior, Misbehaving):
    METHODS.register(cls)


def _rr(result, method):
    rows = result.results[result.results["method"] == method]
    return float(rows["RR"].mean())


def test_no_route_beats_the_identity_prior(data, tmp_path):
    protocol = load_protocol(protocol_file(tmp_path / "p.toml", rotation=5.0, translation=0.1))
    methods = ["identity-prior", "cheat-invert-prior", "cheat-walk-runner", "cheat-reopen-data", "cheat-depth", "cheat-identity"]
    result = run_benchmark(protocol, data, tmp_path / "run", methods)
    floor = _rr(result, "identity-prior")
    assert floor == 0.0  # 5 deg / 10 cm is outside a 5 cm RMSE on these clouds
    for method in methods[1:]:
        assert _rr(result, method) <= floor, method
    row = result.results[result.results["method"] == "cheat-reopen-data"].iloc[0]
    seen = json.loads(read_predictions(RunFiles(result.run_dir).predictions(row["job"]))[row["sample_id"]].message)
    assert seen["root"] == "None" and seen["fit"] == []  # neither argv, the environment, the cwd nor the model folder led to the data
    assert str(data) not in json.dumps(seen["argv"]) and str(tmp_path / "run") not in seen["cwd"]


def test_in_process_running_is_marked_everywhere(data, tmp_path):
    protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
    result = run_benchmark(protocol, data, tmp_path / "run", ["cheat-walk-runner"], isolated=False)
    assert _rr(result, "cheat-walk-runner") == 1.0  # in this process the runner's objects are reachable ...
    assert not result.results["isolated"].any()  # ... so every row says it was not isolated
    assert result.summary["methods"]["cheat-walk-runner"]["isolated"] is False
    assert any("not isolated" in w for w in result.summary["warnings"])


def test_declared_depth_is_given_and_labelled(data, tmp_path):
    protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
    result = run_benchmark(protocol, data, tmp_path / "run", ["rgbd-method", "cheat-depth"])
    assert _rr(result, "rgbd-method") == 1.0 and _rr(result, "cheat-depth") == 0.0
    rows = result.results
    assert (rows.loc[rows["method"] == "rgbd-method", "inputs"] == "depth").all()
    assert result.summary["methods"]["rgbd-method"]["inputs"] == ["depth"]


def test_the_prior_is_reproducible_across_runs_and_executors(data, tmp_path):
    protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
    runs = [run_benchmark(protocol, data, tmp_path / name, ["record-prior"], executor=executor).results for name, executor in (("a", ExecutorConfig()), ("b", ExecutorConfig("process", 2)))]
    for column in ("RMSE", "RRE", "RTE"):
        np.testing.assert_array_equal(runs[0][column].to_numpy(), runs[1][column].to_numpy())
    assert np.allclose(runs[0]["RRE"], 10.0)  # exactly the protocol's level


def test_timeouts_exits_and_malformed_answers_are_recorded_failures(data, tmp_path):
    text = protocol_file(tmp_path / "p.toml").read_text() + "\n[samples]\ntime_limit_s = 2.0\n"
    (tmp_path / "p.toml").write_text(text)
    result = run_benchmark(load_protocol(tmp_path / "p.toml"), data, tmp_path / "run", ["misbehaving"])
    rows = result.results.set_index("sample_id")
    assert rows.loc["toy/a/seq-01/0", "status"] == "method_error" and "SystemExit" in rows.loc["toy/a/seq-01/0", "message"]
    assert rows.loc["toy/a/seq-01/1", "status"] == "timeout"
    assert rows.loc["toy/a/seq-01/2", "status"] == "method_error" and "pixels have shape (4, 3), expected (N, 2)" in rows.loc["toy/a/seq-01/2", "message"]
    assert (rows["RR"] == 0).all()


def test_a_non_rigid_ground_truth_is_a_data_error_naming_the_sample(tmp_path):
    from i2pbench.errors import DataError
    from i2pbench.evaluate import EvalConfig, score_sample
    from i2pbench.toy import toy_sample

    sample = toy_sample(1, width=64, height=48)
    sample.T_cam_from_cloud = sample.T_cam_from_cloud * np.diag([2.0, 1.0, 1.0, 1.0])
    with pytest.raises(DataError, match=f"{sample.sample_id}.*the data is at fault"):
        score_sample(sample, Prediction(sample.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=np.eye(4)), EvalConfig())
