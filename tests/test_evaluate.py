"""The predictions file, per-sample scoring, scene -> dataset -> overall aggregation and `evaluate`."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from i2pbench.cli import app
from i2pbench.evaluate import EvalConfig, results_frame, score_predictions, score_sample
from i2pbench.summary import bootstrap_ci, summarize
from i2pbench.geometry import backproject, invert, make_pose, perturb_pose, transform
from i2pbench.predictions import Prediction, PredictionsError, read_predictions, write_predictions
from i2pbench.sample import EDGE_DTYPE, edges_array
from i2pbench.store import DatasetWriter
from i2pbench.toy import toy_sample

W, H = 160, 120


def small(seed: int, **kw):
    return toy_sample(seed, width=W, height=H, **kw)


def answer(sample, pixels=None, points=None, T=None) -> Prediction:
    """A prediction of correspondences and/or a pose for a sample."""
    empty = pixels is None
    return Prediction(sample.sample_id, np.zeros((0, 2)) if empty else pixels, np.zeros((0, 3)) if empty else points, T_cam_from_cloud=T)


def perfect(sample, n: int = 300, seed: int = 0) -> Prediction:
    """Exact GT correspondences of a sample (no pose: the evaluator estimates it)."""
    cam, uv = backproject(sample.depth_m, sample.intrinsics)
    pick = np.random.default_rng(seed).choice(len(cam), n, replace=False)
    points = transform(invert(sample.T_cam_from_cloud), cam[pick].astype(np.float64))
    return Prediction(sample.sample_id, uv[pick], points, scores=np.ones(n))


# ---------------------------------------------------------------- predictions file


def test_predictions_round_trip(tmp_path):
    a, b = small(0), small(1, frame=1)
    T = perturb_pose(b.T_cam_from_cloud, 1.0, 0.01, np.random.default_rng(0))
    preds = [perfect(a), Prediction(b.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=T, runtime_s=0.25)]
    path = write_predictions(tmp_path / "p.parquet", preds, {"method": "test"})
    back = read_predictions(path)
    assert sorted(back) == sorted([a.sample_id, b.sample_id])
    assert np.array_equal(back[a.sample_id].pixels, preds[0].pixels)
    assert np.array_equal(back[a.sample_id].points, preds[0].points)
    assert np.array_equal(back[a.sample_id].scores, preds[0].scores)
    assert back[a.sample_id].T_cam_from_cloud is None and back[a.sample_id].runtime_s is None
    assert np.array_equal(back[b.sample_id].T_cam_from_cloud, T)
    assert back[b.sample_id].runtime_s == 0.25 and back[b.sample_id].scores is None
    meta = json.loads(pq.read_schema(path).metadata[b"i2pbench"])
    assert meta == {"format_version": 1, "method": "test"}
    assert back[a.sample_id].edges is None


def test_predicted_edges_round_trip_and_are_checked(tmp_path):
    s = small(0)
    edges = edges_array([3, 5], [7, 9], [0.25, 0.5])
    path = write_predictions(tmp_path / "p.parquet", [replace(perfect(s), edges=edges)])
    back = read_predictions(path)[s.sample_id].edges
    assert back.dtype == EDGE_DTYPE and back.tolist() == edges.tolist()
    with pytest.raises(PredictionsError, match="edges must be a 1-D structured array"):
        Prediction(s.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), edges=np.zeros((2, 3)))
    with pytest.raises(PredictionsError, match="non-finite edge scores"):
        Prediction(s.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), edges=edges_array([1], [2], [np.nan]))


def _write_raw(path, columns: dict, metadata=None):
    table = pa.table(columns)
    if metadata is not None:
        table = table.replace_schema_metadata({b"i2pbench": json.dumps(metadata).encode()})
    pq.write_table(table, path)
    return path


PIX = pa.array([[[1.0, 2.0]] * 4], pa.list_(pa.list_(pa.float32(), 2)))
PTS = pa.array([[[1.0, 2.0, 3.0]] * 4], pa.list_(pa.list_(pa.float32(), 3)))


def test_wrong_column_name_is_a_clear_error(tmp_path):
    path = _write_raw(tmp_path / "p.parquet", {"sample_id": ["a/b/c/0"], "pixel": PIX, "points": PTS})
    with pytest.raises(PredictionsError, match=r"unknown column\(s\) \['pixel'\]"):
        read_predictions(path)
    path = _write_raw(tmp_path / "q.parquet", {"sample_id": ["a/b/c/0"], "points": PTS})
    with pytest.raises(PredictionsError, match=r"missing required column\(s\) \['pixels'\]"):
        read_predictions(path)


def test_wrong_column_type_names_the_column(tmp_path):
    bad = pa.array([["x", "y"]], pa.list_(pa.string()))
    path = _write_raw(tmp_path / "p.parquet", {"sample_id": ["a/b/c/0"], "pixels": PIX, "points": PTS, "scores": bad})
    with pytest.raises(PredictionsError, match="column 'scores' has type"):
        read_predictions(path)


def test_float64_columns_are_accepted(tmp_path):
    pix = pa.array([[[1.5, 2.5]] * 4], pa.list_(pa.list_(pa.float64(), 2)))
    path = _write_raw(tmp_path / "p.parquet", {"sample_id": ["a/b/c/0"], "pixels": pix, "points": PTS})
    assert read_predictions(path)["a/b/c/0"].pixels[0].tolist() == [1.5, 2.5]


def test_variable_length_lists_from_pandas_are_accepted_and_bad_entries_named(tmp_path):
    good = pd.DataFrame({"sample_id": ["a/b/c/0", "a/b/c/1"], "pixels": [[[1.0, 2.0], [3.0, 4.0]], []], "points": [[[1.0, 2.0, 3.0]] * 2, []]})
    good.to_parquet(tmp_path / "good.parquet")
    back = read_predictions(tmp_path / "good.parquet")
    assert back["a/b/c/0"].pixels.tolist() == [[1, 2], [3, 4]] and back["a/b/c/1"].points.shape == (0, 3)
    bad = pd.DataFrame({"sample_id": ["a/b/c/0", "a/b/c/1"], "pixels": [[[1.0, 2.0]], [[1.0, 2.0], [3.0, 4.0, 5.0]]], "points": [[[1.0, 2.0, 3.0]], [[1.0, 2.0, 3.0]] * 2]})
    bad.to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(PredictionsError, match=r"column 'pixels' .*sample a/b/c/1: an entry of length 3, expected 2"):
        read_predictions(tmp_path / "bad.parquet")


def test_malformed_rows_name_the_sample(tmp_path):
    short = pa.array([[[1.0, 2.0, 3.0]] * 3], pa.list_(pa.list_(pa.float32(), 3)))
    path = _write_raw(tmp_path / "p.parquet", {"sample_id": ["ds/sc/seq/7"], "pixels": PIX, "points": short})
    with pytest.raises(PredictionsError, match="sample ds/sc/seq/7: 4 pixels but 3 points"):
        read_predictions(path)
    path = _write_raw(tmp_path / "d.parquet", {"sample_id": ["s/1", "s/1"], "pixels": pa.concat_arrays([PIX, PIX]), "points": pa.concat_arrays([PTS, PTS])})
    with pytest.raises(PredictionsError, match="s/1 appears twice"):
        read_predictions(path)
    path = _write_raw(tmp_path / "v.parquet", {"sample_id": ["s/1"], "pixels": PIX, "points": PTS}, {"format_version": 2})
    with pytest.raises(PredictionsError, match="format_version 2"):
        read_predictions(path)
    with pytest.raises(PredictionsError, match="no such predictions file"):
        read_predictions(tmp_path / "absent.parquet")


# ---------------------------------------------------------------- per-sample scoring


def test_given_pose_metrics_and_statuses():
    s = small(2)
    cfg = EvalConfig(rr_threshold=0.05)
    shift = make_pose(np.eye(3), [0.0, 0.03, 0.0]) @ s.T_cam_from_cloud
    row = score_sample(s, answer(s, T=shift), cfg)
    assert row["status"] == "ok" and row["pose_source"] == "given"
    assert row["RMSE"] == pytest.approx(0.03) and row["RTE"] == pytest.approx(0.03) and row["RR"] == 1.0
    assert np.isnan(row["IR"]) and np.isnan(row["FMR"])  # pose-only answer: no correspondence metrics
    assert score_sample(s, answer(s, T=make_pose(np.eye(3), [0.06, 0, 0]) @ s.T_cam_from_cloud), cfg)["RR"] == 0.0
    squashed = s.T_cam_from_cloud.copy()
    squashed[:3, :3] *= 2
    assert score_sample(s, answer(s, T=squashed), cfg)["status"] == "invalid_pose"
    few = perfect(s, n=3)
    row = score_sample(s, answer(s, few.pixels, few.points), cfg)
    assert row["status"] == "too_few" and row["RR"] == 0.0 and row["IR"] == 1.0 and row["n_corr"] == 3


def test_pose_from_bad_correspondences_is_a_failure_not_an_exception():
    s = small(3)
    pred = perfect(s, n=20)
    collinear = np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0])
    row = score_sample(s, answer(s, pred.pixels, collinear), EvalConfig())
    assert row["status"] == "failed_pose" and row["RR"] == 0.0 and "collinear" in row["message"]


def test_known_inlier_share_gives_that_ir_and_fmr():
    s = small(4)
    pred = perfect(s, n=200)
    points = pred.points.astype(np.float64)
    points[:150] += [0.0, 0.0, 0.3]  # 25 % inliers remain
    row = score_sample(s, answer(s, pred.pixels, points), EvalConfig())
    assert row["IR"] == pytest.approx(0.25) and row["FMR"] == 1.0 and row["IR_no_depth_share"] == 0.0
    assert row["FMR"] == 1.0
    assert score_sample(s, answer(s, pred.pixels, points), EvalConfig(fmr_threshold=0.3))["FMR"] == 0.0


def test_edge_precision_against_the_gt_edges():
    """3 predicted edges, 2 of them GT edges with IoU > 0 (one GT pair has IoU 0: no edge): 2/3; no
    predicted edges or no GT edges: NaN, left out of the scene means."""
    samples = [small(4), small(5, frame=1), small(6, frame=2)]
    samples[0].edges = edges_array([1, 2, 4], [10, 11, 12], [0.4, 0.0, 0.2])
    samples[1].edges, samples[2].edges = edges_array([1], [10], [0.3]), None
    predicted = edges_array([1, 2, 4], [10, 11, 12], [0.9, 0.8, 0.7])
    preds = {s.sample_id: replace(perfect(s), edges=predicted) for s in samples}
    preds[samples[1].sample_id] = perfect(samples[1])  # predicts no edges
    results = score_predictions(samples, preds, EvalConfig()).set_index("sample_id")
    assert results.loc[samples[0].sample_id, "edge_precision"] == pytest.approx(2 / 3)
    assert np.isnan(results.loc[samples[1].sample_id, "edge_precision"]) and np.isnan(results.loc[samples[2].sample_id, "edge_precision"])
    assert summarize(results.reset_index(), EvalConfig())["overall"]["edge_precision"] == pytest.approx(2 / 3)


def test_rescaled_cloud_is_scored_in_metres():
    s = small(5)
    scale = 0.5
    s.points = (s.points * scale).astype(np.float32)
    s.T_cam_from_cloud = s.T_cam_from_cloud.copy()
    s.T_cam_from_cloud[:3, 3] *= scale
    s.source["cloud_scale"] = scale
    T_est = make_pose(np.eye(3), [0.04 * scale, 0, 0]) @ s.T_cam_from_cloud  # 4 cm in metres
    row = score_sample(s, answer(s, T=T_est), EvalConfig(rr_threshold=0.05))
    assert row["RMSE"] == pytest.approx(0.04) and row["RTE"] == pytest.approx(0.04) and row["RR"] == 1.0


def test_missing_sample_counts_as_failed():
    samples = [small(6), small(7, frame=1)]
    results = score_predictions(samples, {samples[0].sample_id: perfect(samples[0])}, EvalConfig())
    missing = results.set_index("sample_id").loc[samples[1].sample_id]
    assert missing["status"] == "missing" and missing["RR"] == 0.0 and missing["IR"] == 0.0
    summary = summarize(results, EvalConfig())
    assert summary["overall"]["n_failed"] == 1 and summary["overall"]["RR"] == 0.5


def test_eval_config_keys_are_strict():
    with pytest.raises(ValueError, match="rr_treshold"):
        EvalConfig.from_dict({"rr_treshold": 0.1})
    cfg = EvalConfig.from_dict({"rr_threshold": 0.1, "rr_threshold_by_dataset": {"7scenes": 0.025}})
    assert cfg.rr_threshold_for("7scenes") == 0.025 and cfg.rr_threshold_for("tum") == 0.1
    with pytest.raises(ValueError, match="pnp_setting"):
        EvalConfig(pnp_setting="magic")


# ---------------------------------------------------------------- metric variants


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _rotated_answer(sample, shift_m: float):
    """A given pose whose relative rotation R_est^T R_gt is Rz(4 deg) Rx(3 deg) (Euler 'xzy' angles 3, 4,
    0: an Euler sum of 7 deg; geodesic angle arccos((cos 3 + cos 4 + cos 3 cos 4 - 1) / 2) = 4.9996 deg)
    and whose translation is off by `shift_m` along x."""
    R_gt, t_gt = sample.T_cam_from_cloud[:3, :3], sample.T_cam_from_cloud[:3, 3]
    R_diff = _rot("z", 4.0) @ _rot("x", 3.0)
    return answer(sample, T=make_pose(R_gt @ R_diff.T, t_gt + [shift_m, 0.0, 0.0]))


GEODESIC_3_4 = np.degrees(np.arccos((np.cos(np.radians(3)) + np.cos(np.radians(4)) + np.cos(np.radians(3)) * np.cos(np.radians(4)) - 1) / 2))


def test_euler_sum_rre_against_a_hand_computed_rotation():
    from i2pbench.metrics import euler_sum_error_deg, rotation_error_deg

    s = small(20)
    T_est = _rotated_answer(s, 0.0).T_cam_from_cloud
    assert euler_sum_error_deg(s.T_cam_from_cloud, T_est) == pytest.approx(7.0)
    assert rotation_error_deg(s.T_cam_from_cloud, T_est) == pytest.approx(GEODESIC_3_4) and GEODESIC_3_4 == pytest.approx(4.9996, abs=1e-4)
    row = score_sample(s, _rotated_answer(s, 0.0), EvalConfig(rre_definition="euler_sum"))
    assert row["RRE"] == pytest.approx(GEODESIC_3_4) and row["RRE_euler"] == pytest.approx(7.0)  # MATR's column kept
    rows = results_frame([{**row, "RR": 1.0}])
    assert summarize(rows, EvalConfig(rre_definition="euler_sum", bootstrap_samples=0))["overall"]["RRE"] == pytest.approx(7.0)
    assert summarize(rows, EvalConfig(bootstrap_samples=0))["overall"]["RRE"] == pytest.approx(GEODESIC_3_4)


def test_rr_on_rte_and_rre_thresholds():
    s = small(21)
    kitti = EvalConfig(rr_definition="rte_rre", rr_rte_m=0.5, rr_rre_deg=6.0, rte_definition="cloud_origin")
    row = score_sample(s, _rotated_answer(s, 0.3), kitti)
    assert row["RTE"] == pytest.approx(0.3) and row["rr_threshold"] == 0.5  # MATR's ||t_gt - t_est||
    # between camera centres: c = -R^T t, so c_est - c_gt = (I - R_diff) R_gt^T t_gt - R_diff R_gt^T (0.3, 0, 0)
    R_gt, t_gt, R_diff = s.T_cam_from_cloud[:3, :3], s.T_cam_from_cloud[:3, 3], _rot("z", 4.0) @ _rot("x", 3.0)
    centre_shift = (np.eye(3) - R_diff) @ R_gt.T @ t_gt - R_diff @ R_gt.T @ np.array([0.3, 0.0, 0.0])
    centred = score_sample(s, _rotated_answer(s, 0.3), EvalConfig(rr_definition="rte_rre", rr_rte_m=0.5, rr_rre_deg=6.0))
    assert centred["RTE"] == pytest.approx(np.linalg.norm(centre_shift), rel=1e-6) and abs(centred["RTE"] - 0.3) > 1e-3
    assert row["RR"] == 1.0  # 0.3 m < 0.5 m and 4.9996 deg (geodesic) < 6 deg, although RMSE >= 0.3 m
    assert score_sample(s, _rotated_answer(s, 0.3), EvalConfig(rr_threshold=0.05))["RR"] == 0.0  # MATR: on RMSE
    assert score_sample(s, _rotated_answer(s, 0.3), EvalConfig(rr_definition="rte_rre", rr_rte_m=0.5, rr_rre_deg=6.0, rre_definition="euler_sum"))["RR"] == 0.0  # 7 deg
    assert score_sample(s, _rotated_answer(s, 0.3), EvalConfig(rr_definition="rte_rre", rr_rte_m=0.2, rr_rre_deg=6.0))["RR"] == 0.0  # 0.3 m
    text = summarize(results_frame([row]), kitti)["definitions"]
    assert "RTE < 0.5 m and RRE < 6.0 deg" in text["RR"] and "rr_definition = rte_rre" in text["variant"]


def test_rr_at_a_per_method_threshold():
    s = small(22)
    cfg = EvalConfig(rr_threshold=0.05, rr_threshold_by_dataset={s.dataset: 0.08}, rr_threshold_by_method={"lenient": 0.3})
    shifted = answer(s, T=make_pose(np.eye(3), [0.1, 0.0, 0.0]) @ s.T_cam_from_cloud)  # RMSE 0.1 m
    strict, lenient = score_sample(s, shifted, cfg, method="strict"), score_sample(s, shifted, cfg, method="lenient")
    assert (strict["rr_threshold"], strict["RR"]) == (0.08, 0.0) and (lenient["rr_threshold"], lenient["RR"]) == (0.3, 1.0)
    assert score_sample(s, shifted, cfg)["rr_threshold"] == 0.08  # no method row: the dataset's threshold
    assert "per method row: {'lenient': 0.3} m" in summarize(results_frame([lenient]), cfg)["definitions"]["RR"]


def test_variant_keys_are_checked_and_named():
    for bad in ({"rre_definition": "euler"}, {"rr_definition": "rte"}, {"rte_definition": "origin"}, {"averaging": "scenes"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            EvalConfig.from_dict(bad)
    with pytest.raises(ValueError, match="rre_definition"):
        EvalConfig(rre_definition="quaternion")
    with pytest.raises(ValueError, match="rr_threshold_by_method"):
        EvalConfig(rr_threshold_by_method={"m": -1.0})
    with pytest.raises(ValueError, match="rr_rte_m"):
        EvalConfig(rr_rte_m=0.0)
    from i2pbench.evaluate import definitions

    assert definitions(EvalConfig())["variant"].startswith("2D3D-MATR definitions")
    assert "camera centres" in definitions(EvalConfig())["RTE"]
    matr_rte = definitions(EvalConfig(rte_definition="cloud_origin"))
    assert "rte_definition = cloud_origin" in matr_rte["variant"] and "||t_gt - t_est||" in matr_rte["RTE"]
    text = definitions(EvalConfig(rre_definition="euler_sum", averaging="pairs"))["variant"]
    assert "rre_definition = euler_sum" in text and "averaging = pairs" in text and "rr_definition" not in text


# ---------------------------------------------------------------- aggregation


def _row(dataset, scene, k, RR, IR, RRE=np.nan, status="ok"):
    return {"sample_id": f"{dataset}/{scene}/s/{k}", "dataset": dataset, "scene": scene, "split": "test",
            "IR": IR, "IR_depth": IR, "IR_px": IR, "FMR": float(IR >= 0.1), "FMR_px": float(IR >= 0.1), "RR": RR,
            "RMSE": 0.01 if RR else 0.2, "RRE": RRE, "RRE_euler": 1.5 * RRE, "RTE": RRE / 100, "n_corr": 10, "IR_no_depth_share": 0.0,
            "edge_precision": np.nan, "n_pnp_inliers": 5, "pose_source": "estimated", "status": status, "message": "",
            "rr_threshold": 0.05, "runtime_s": np.nan}


def test_scene_then_dataset_averaging_on_a_hand_made_table():
    rows = [
        _row("d1", "A", 0, 1.0, 0.8, RRE=1.0), _row("d1", "A", 1, 1.0, 0.6, RRE=3.0),
        _row("d1", "A", 2, 1.0, 0.4, RRE=2.0), _row("d1", "A", 3, 0.0, 0.2, RRE=40.0),
        _row("d1", "B", 0, 0.0, 0.0, status="failed_pose"), _row("d1", "B", 1, 1.0, 0.5, RRE=6.0),
        _row("d2", "C", 0, 1.0, 1.0, RRE=0.5),
    ]
    summary = summarize(results_frame(rows), EvalConfig(bootstrap_samples=200))
    A, B, d1, overall = summary["scenes"]["d1/A"], summary["scenes"]["d1/B"], summary["datasets"]["d1"], summary["overall"]
    assert A["RR"] == 0.75 and A["IR"] == pytest.approx(0.5) and B["RR"] == 0.5 and B["IR"] == 0.25
    assert A["RRE"] == pytest.approx(2.0)  # over registered pairs only
    assert A["RRE_all"] == pytest.approx(46 / 4)  # over all pairs with a pose
    assert d1["RR"] == pytest.approx(0.625) and d1["RR_pairs"] == pytest.approx(4 / 6)  # scene mean vs pair mean
    assert d1["IR"] == pytest.approx(0.375) and d1["RRE"] == pytest.approx(4.0)
    assert d1["n_samples"] == 6 and d1["n_failed"] == 1 and d1["n_scenes"] == 2
    assert overall["RR"] == pytest.approx((0.75 + 0.5 + 1.0) / 3)  # mean over all scenes
    assert overall["RR_pairs"] == pytest.approx(5 / 7)
    lo, hi = overall["RR_ci"]
    assert lo <= overall["RR"] <= hi and lo < hi
    assert summary["datasets"]["d2"]["RR_ci"] == [1.0, 1.0]  # one all-registered scene: no spread
    assert summarize(results_frame(rows), EvalConfig(bootstrap_samples=200))["overall"]["RR_ci"] == [lo, hi]  # seeded
    assert set(summary["definitions"]) >= {"IR", "IR_px", "FMR", "RMSE", "RR", "RRE", "RTE", "averaging", "ci"}
    assert "0.05 m" in summary["definitions"]["RR"]
    json.dumps(summary, allow_nan=False)  # strict JSON: NaN written as null


def test_pair_mean_averaging_on_the_hand_made_table():
    rows = [
        _row("d1", "A", 0, 1.0, 0.8, RRE=1.0), _row("d1", "A", 1, 1.0, 0.6, RRE=3.0),
        _row("d1", "A", 2, 1.0, 0.4, RRE=2.0), _row("d1", "A", 3, 0.0, 0.2, RRE=40.0),
        _row("d1", "B", 0, 0.0, 0.0, status="failed_pose"), _row("d1", "B", 1, 1.0, 0.5, RRE=6.0),
        _row("d2", "C", 0, 1.0, 1.0, RRE=0.5),
    ]
    summary = summarize(results_frame(rows), EvalConfig(averaging="pairs", bootstrap_samples=200))
    d1, overall = summary["datasets"]["d1"], summary["overall"]
    assert summary["scenes"]["d1/A"]["RR"] == 0.75  # scene blocks do not change
    assert d1["RR"] == pytest.approx(4 / 6) and d1["IR"] == pytest.approx(2.5 / 6)  # not 0.625 and 0.375 (scene means)
    assert d1["RRE"] == pytest.approx((1 + 3 + 2 + 6) / 4)  # registered pairs of both scenes: 3.0, not 4.0
    assert overall["RR"] == pytest.approx(5 / 7) == overall["RR_pairs"]
    lo, hi = overall["RR_ci"]
    assert lo <= 5 / 7 <= hi
    assert "Averaging 'pairs'" in summary["definitions"]["averaging"] and "pair-mean" in summary["definitions"]["ci"]


def test_bootstrap_interval_of_a_known_mean_shrinks_with_more_samples():
    rng = np.random.default_rng(0)
    few = bootstrap_ci([rng.random(20) < 0.5], 2000, 0.95, seed=1)
    many = bootstrap_ci([rng.random(2000) < 0.5], 2000, 0.95, seed=1)
    assert few[0] < 0.5 < few[1] and many[0] < 0.5 < many[1]
    assert (many[1] - many[0]) < (few[1] - few[0]) / 5
    assert np.isnan(bootstrap_ci([np.array([np.nan])], 100, 0.95, seed=0)).all()


# ---------------------------------------------------------------- end to end


@pytest.fixture()
def dataset(tmp_path):
    data = tmp_path / "data"
    writer = DatasetWriter(data, "toy", "toy", "1", {})
    samples = {"room": [small(10, frame=0), small(11, frame=1)], "hall": [small(12, scene="hall", frame=0)]}
    for scene, items in samples.items():
        with writer.scene(scene) as sw:
            for s in items:
                sw.add(s)
    return data, [s for items in samples.values() for s in items]


def test_evaluate_end_to_end_with_perfect_predictions(dataset, tmp_path):
    data, samples = dataset
    pred_path = write_predictions(tmp_path / "pred.parquet", [perfect(s) for s in samples])
    out = tmp_path / "eval"
    result = CliRunner().invoke(app, ["evaluate", "--data", str(data), "--predictions", str(pred_path), "--rr-threshold", "0.05", "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "overall (mean of scenes)" in result.output and "toy/room" in result.output
    results = pd.read_parquet(out / "results.parquet")
    assert len(results) == 3 and (results["status"] == "ok").all()
    assert (results["RR"] == 1).all() and (results["IR"] == 1).all() and (results["IR_px"] == 1).all()
    assert results["RMSE"].max() < 1e-4
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"overall", "datasets", "scenes", "definitions"}
    assert set(summary["scenes"]) == {"toy/room", "toy/hall"}
    for block in (summary["overall"], summary["datasets"]["toy"], summary["scenes"]["toy/room"]):
        assert block["RR"] == 1.0 and block["IR"] == 1.0 and block["FMR"] == 1.0 and block["n_failed"] == 0
        assert all(k in block for k in ("IR", "IR_px", "FMR", "RR", "RMSE", "RRE", "RTE", "n_samples", "n_failed"))


def test_evaluate_takes_the_variant_options(dataset, tmp_path):
    data, samples = dataset
    preds = [Prediction(s.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=_rotated_answer(s, 0.3).T_cam_from_cloud) for s in samples]
    pred_path = write_predictions(tmp_path / "pred.parquet", preds)
    args = ["evaluate", "--data", str(data), "--predictions", str(pred_path), "--no-progress", "--rr-rule", "rte_rre", "--rr-rte", "0.5", "--rr-rre", "6", "--averaging", "pairs"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "geodesic")])
    assert result.exit_code == 0, result.output
    assert pd.read_parquet(tmp_path / "geodesic" / "results.parquet")["RR"].tolist() == [1.0, 1.0, 1.0]  # 0.3 m, 4.9996 deg
    result = CliRunner().invoke(app, [*args, "--rre", "euler_sum", "--out", str(tmp_path / "euler")])
    assert pd.read_parquet(tmp_path / "euler" / "results.parquet")["RR"].tolist() == [0.0, 0.0, 0.0]  # 7 deg
    summary = json.loads((tmp_path / "euler" / "summary.json").read_text())
    assert summary["overall"]["RRE_all"] == pytest.approx(7.0) and summary["config"]["averaging"] == "pairs"
    result = CliRunner().invoke(app, [*args, "--label", "mine", "--rr-threshold-method", "mine=0.2", "--out", str(tmp_path / "mine")])
    assert pd.read_parquet(tmp_path / "mine" / "results.parquet")["rr_threshold"].tolist() == [0.2, 0.2, 0.2]
    bad = CliRunner().invoke(app, [*args, "--rre", "quaternion", "--out", str(tmp_path / "bad")])
    assert bad.exit_code != 0 and "rre_definition" in bad.output


def test_evaluate_counts_missing_and_filters_scenes(dataset, tmp_path):
    data, samples = dataset
    pred_path = write_predictions(tmp_path / "pred.parquet", [perfect(samples[0])])
    out = tmp_path / "eval"
    result = CliRunner().invoke(app, ["evaluate", "--data", str(data), "--predictions", str(pred_path), "--out", str(out), "--scene", "room", "--pnp", "fast", "--no-progress"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["scenes"]) == ["toy/room"]
    assert summary["overall"]["n_samples"] == 2 and summary["overall"]["n_failed"] == 1 and summary["overall"]["RR"] == 0.5
    assert summary["overall"]["status_counts"] == {"missing": 1, "ok": 1}


def test_evaluate_reports_a_bad_predictions_file(dataset, tmp_path):
    data, _ = dataset
    path = _write_raw(tmp_path / "p.parquet", {"sample_id": ["a/b/c/0"], "pixel": PIX, "points": PTS})
    result = CliRunner().invoke(app, ["evaluate", "--data", str(data), "--predictions", str(path), "--out", str(tmp_path / "e"), "--no-progress"])
    assert result.exit_code == 1 and "unknown column(s) ['pixel']" in result.output


# ---------------------------------------------------------------- real data


def test_matr_style_gt_matches_on_real_7scenes_depth(realdata):
    """Two real 7-Scenes stairs frames: the cloud is frame 1's depth in the world frame, the image frame 0.
    MATR's GT matches (mutual nearest neighbours within 3.75 cm and 8 px) must score IR = 1 and register."""
    from scipy.spatial import cKDTree

    from i2pbench.geometry import project
    from i2pbench.imageio import read_gray16
    from i2pbench.sample import Sample

    seq = realdata / "7scenes" / "kapture_samples_stairs" / "stairs" / "seq-01"
    if not seq.is_dir():
        pytest.skip(f"{seq} not found")
    K = np.array([[585.0, 0, 320.0], [0, 585.0, 240.0], [0, 0, 1]])  # 7-Scenes depth camera
    depth = {k: read_gray16(seq / f"frame-00000{k}.depth.png") for k in (0, 1)}
    for d in depth.values():
        d[d == 65535] = 0
    pose = {k: np.loadtxt(seq / f"frame-00000{k}.pose.txt") for k in (0, 1)}  # camera-to-world
    cam1, _ = backproject(depth[1] / 1000.0, K, max_depth=6.0)
    rng = np.random.default_rng(0)
    cloud = transform(pose[1], cam1[rng.choice(len(cam1), 30000, replace=False)].astype(np.float64)).astype(np.float32)
    sample = Sample("7scenes", "stairs", "seq-01", 0, "test", np.zeros((480, 640, 3), np.uint8), K, cloud,
                    np.zeros_like(cloud, np.uint8), invert(pose[0]), depth=depth[0], depth_scale=1000.0)
    cam0, uv = backproject(sample.depth_m, K, max_depth=6.0)
    cloud_cam = transform(sample.T_cam_from_cloud, cloud.astype(np.float64))
    dist, j = cKDTree(cloud_cam).query(cam0)
    _, back = cKDTree(cam0).query(cloud_cam[j])
    proj, _ = project(cloud_cam[j], K)
    keep = (back == np.arange(len(cam0))) & (dist < 0.0375) & (np.linalg.norm(proj - uv, axis=1) < 8)
    assert keep.sum() > 5000  # the frames overlap
    pixels, points = uv[keep], cloud[j[keep]]
    cfg = EvalConfig(rr_threshold=0.025)
    row = score_sample(sample, answer(sample, pixels, points), cfg)
    assert row["status"] == "ok" and row["IR"] == 1.0 and row["IR_px"] == 1.0 and row["IR_no_depth_share"] == 0.0
    assert row["RR"] == 1.0 and row["RRE"] < 0.2 and row["RTE"] < 0.01  # GT rotations there are not orthonormal
    wrong = points.copy()
    swap = rng.random(len(points)) < 0.5
    wrong[swap] = cloud[rng.integers(0, len(cloud), swap.sum())]
    row = score_sample(sample, answer(sample, pixels, wrong), cfg)
    assert abs(row["IR"] - (1 - swap.mean())) < 0.05 and row["RR"] == 1.0
