"""Method interface, registry, strict configs and the built-in methods (identity-prior, oracle, predictions)."""

from __future__ import annotations

import importlib.metadata
import pickle
from dataclasses import dataclass

import numpy as np
import pytest

from i2pbench.config import ConfigError, from_mapping, parse_assignments
from i2pbench.evaluate import EvalConfig, score_sample
from i2pbench.geometry import perturb_pose, transform
from i2pbench.errors import PluginError
from i2pbench.method import METHODS, LeakError, Method, MissingPrediction, Prediction, SampleView, create_method, view_fields
from i2pbench.predictions import Prediction as FilePrediction
from i2pbench.predictions import write_predictions
from i2pbench.toy import toy_sample

EVAL = EvalConfig(rr_threshold=0.05, bootstrap_samples=0)


@pytest.fixture(scope="module")
def sample():
    return toy_sample(3, width=320, height=240)


class EchoMethod(Method):
    """A method defined outside the package, found through an entry point in the tests below."""

    name = "echo"

    def predict(self, view, prior):
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior)


# ---------------------------------------------------------------- the view hides GT


def view_of(sample, inputs=frozenset()):
    return SampleView(view_fields(sample, inputs))


def test_depth_is_hidden_unless_declared(sample):
    assert view_of(sample).depth is None and view_of(sample).depth_m is None
    np.testing.assert_array_equal(view_of(sample, {"depth"}).depth_m, sample.depth_m)


def test_an_unknown_input_is_refused_when_the_class_is_made():
    with pytest.raises(TypeError, match=r"Typo.inputs: unknown input\(s\) \['dept'\]"):
        type("Typo", (Method,), {"name": "typo", "inputs": frozenset({"dept"})})


def test_sample_view_hides_ground_truth(sample):
    view = view_of(sample, {"depth"})
    for name in ("T_cam_from_cloud", "edges", "source", "overlap"):
        with pytest.raises(LeakError, match=name):
            getattr(view, name)
    assert view.sample_id == sample.sample_id and (view.width, view.height) == (320, 240)
    np.testing.assert_array_equal(view.points, sample.points)
    np.testing.assert_array_equal(view.depth_m, sample.depth_m)
    with pytest.raises(ValueError):
        view.points[0, 0] = 1.0  # read-only: a method cannot change what is scored
    with pytest.raises(AttributeError):
        view.image = None
    with pytest.raises(TypeError):
        pickle.dumps(view)
    assert not any(v is sample for v in (getattr(view, s) for s in SampleView.__slots__))


# ---------------------------------------------------------------- built-in methods


def test_identity_prior_returns_the_prior(sample):
    prior = perturb_pose(sample.T_cam_from_cloud, 5.0, 0.1, np.random.default_rng(0))
    pred = create_method("identity-prior").predict(view_of(sample), prior)
    np.testing.assert_array_equal(pred.T_cam_from_cloud, prior)
    assert len(pred.pixels) == 0


def test_oracle_without_noise_is_exact(sample):
    oracle = create_method("oracle", {"pixel_noise_px": 0.0, "outlier_ratio": 0.0, "max_correspondences": 500})
    assert oracle.uses_ground_truth
    pred = oracle.predict(sample, np.eye(4))
    assert len(pred.pixels) == 500
    cam = transform(sample.T_cam_from_cloud, pred.points.astype(np.float64))
    uv = cam[:, :2] / cam[:, 2:] * sample.intrinsics[[0, 1], [0, 1]] + sample.intrinsics[:2, 2]
    np.testing.assert_allclose(pred.pixels, uv, atol=1e-3)
    row = score_sample(sample, pred, EVAL)
    assert row["IR"] == 1.0 and row["RR"] == 1.0 and row["RMSE"] < 1e-3


def test_oracle_outlier_share_sets_the_inlier_ratio(sample):
    pred = create_method("oracle", {"outlier_ratio": 0.5, "max_correspondences": 1000}).predict(sample, np.eye(4))
    row = score_sample(sample, pred, EVAL)
    assert abs(row["IR"] - 0.5) < 0.05
    again = create_method("oracle", {"outlier_ratio": 0.5, "max_correspondences": 1000}).predict(sample, np.eye(4))
    np.testing.assert_array_equal(pred.pixels, again.pixels)  # seeded by the sample id
    other = create_method("oracle", {"outlier_ratio": 0.5, "max_correspondences": 1000, "seed": 1}).predict(sample, np.eye(4))
    assert not np.array_equal(pred.pixels, other.pixels)


def test_predictions_method_reads_a_file(tmp_path, sample):
    pose = perturb_pose(sample.T_cam_from_cloud, 1.0, 0.01, np.random.default_rng(2))
    path = write_predictions(tmp_path / "pred.parquet", [FilePrediction(sample.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=pose, runtime_s=0.25, timings={"solve": 0.2})])
    method = create_method("predictions", {"path": str(path)})
    pred = method.predict(view_of(sample), np.eye(4))
    np.testing.assert_array_equal(pred.T_cam_from_cloud, pose)
    assert pred.runtime_s == 0.25 and pred.timings == {"solve": 0.2}
    failed = write_predictions(tmp_path / "failed.parquet", [FilePrediction(sample.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), status="method_error", message="no convergence")])
    said = create_method("predictions", {"path": str(failed)}).predict(view_of(sample), np.eye(4))
    assert (said.status, said.message) == ("method_error", "no convergence")  # the file's own failure, kept
    other = toy_sample(4, frame=9, width=64, height=48)
    with pytest.raises(MissingPrediction, match=other.sample_id):
        method.predict(view_of(other), np.eye(4))
    before = method.fingerprint()["sha256"]
    write_predictions(path, [FilePrediction(sample.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=np.eye(4))])
    assert create_method("predictions", {"path": str(path)}).fingerprint()["sha256"] != before
    with pytest.raises(ConfigError, match="missing required key 'path'"):
        create_method("predictions")


def test_prediction_checks_its_arrays():
    with pytest.raises(ValueError, match="timing 'match'"):
        Prediction("d/s/q/0", np.zeros((0, 2)), np.zeros((0, 3)), timings={"match": float("nan")})
    with pytest.raises(ValueError, match="2 pixels but 1 points"):
        Prediction("d/s/q/0", np.zeros((2, 2)), np.zeros((1, 3)))


# ---------------------------------------------------------------- registry and configs


def test_unknown_config_key_is_named():
    with pytest.raises(ConfigError, match="'outlier_rate'"):
        create_method("oracle", {"outlier_rate": 0.5})
    with pytest.raises(ConfigError, match="key 'outlier_ratio': expected a number"):
        create_method("oracle", {"outlier_ratio": "half"})
    with pytest.raises(ConfigError, match="outlier_ratio in"):
        create_method("oracle", {"outlier_ratio": 1.5})
    with pytest.raises(PluginError, match="unknown method 'nope'.*identity-prior"):
        create_method("nope")


@dataclass
class Inner:
    radius: float = 1.0


@dataclass
class Outer:
    inner: list[Inner]


def test_nested_config_errors_name_the_path():
    assert from_mapping(Outer, {"inner": [{"radius": 2}]}, "f.toml").inner[0].radius == 2.0
    with pytest.raises(ConfigError, match=r"f.toml: unknown key 'inner\[1\].radiu'"):
        from_mapping(Outer, {"inner": [{}, {"radiu": 1}]}, "f.toml")
    assert parse_assignments(["oracle.outlier_ratio=0.5", "predictions.path=a/b.parquet"]) == {"oracle": {"outlier_ratio": 0.5}, "predictions": {"path": "a/b.parquet"}}
    with pytest.raises(ConfigError, match="METHOD.KEY=VALUE"):
        parse_assignments(["outlier_ratio=0.5"])


def _entry_points_with(monkeypatch, **values):
    points = [importlib.metadata.EntryPoint(name=n, value=v, group=METHODS.group) for n, v in values.items()]
    real = importlib.metadata.entry_points

    def fake(**kw):
        return importlib.metadata.EntryPoints(points) if kw.get("group") == METHODS.group else real(**kw)

    monkeypatch.setattr(importlib.metadata, "entry_points", fake)


def test_entry_point_registration(monkeypatch):
    _entry_points_with(monkeypatch, echo=f"{__name__}:EchoMethod", broken="no_such_module_xyz:Thing", notamethod=f"{__name__}:EVAL")
    assert {"echo", "broken", "identity-prior", "oracle", "predictions"} <= set(METHODS.names())
    assert METHODS.get("echo") is EchoMethod
    view = view_of(toy_sample(0, width=64, height=48))
    assert create_method("echo").predict(view, np.eye(4)).T_cam_from_cloud[0, 0] == 1.0
    with pytest.raises(PluginError, match="no_such_module_xyz"):
        METHODS.get("broken")
    with pytest.raises(PluginError, match="not a subclass"):
        METHODS.get("notamethod")
