"""`hgi2p` end to end on MATR's synthetic reference room with slic segments (160x120, 6000 points):
shapes and finiteness of every stage, gradients into MP-mining and HE-adapting, a short `tiny` training
(session fixture) lowering both losses, the noprune row as an inference-only superset, the ablation
switches, determinism, what predict may read, the segments requirement and fine-tuning."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch
from safetensors.torch import load_file

from i2pbench.config import from_mapping
from i2pbench.errors import ConfigError
from i2pbench.geometry import invert, perturb_pose, transform
from i2pbench.method import METHODS, FitConfig, LeakError, Method, SampleView, view_fields
from i2pbench.methods.hgi2p import HgI2P, HgI2PConfig
from i2pbench.methods.hgi2p.data import HgTrainingPairs, collate
from i2pbench.methods.hgi2p.model import HgI2PModel
from i2pbench.methods.matr.checkpoint import read_log
from i2pbench.methods.matr.losses import fine_loss
from i2pbench.methods.matr.reference import make_reference_data
from i2pbench.metrics import edge_precision
from i2pbench.predictions import Prediction
from i2pbench.protocol import load_protocol
from i2pbench.reader import SampleReader
from i2pbench.runner import run_benchmark
from i2pbench.runplan import DataIndex
from i2pbench.sample import edges_array

FIT = FitConfig(protocol="test", cell="hgi2p", seed=0)
NOISE = {"prior_noise_deg": 5.0, "prior_noise_m": 0.1}
TRAIN = {"epochs": 16, "max_points": 2000, "val_max_samples": 1, **NOISE}  # the edge term drops once the features align (~10 epochs)
QUICK = {"epochs": 1, "max_points": 600, "val_max_samples": 1, **NOISE}  # the determinism runs
RELAXED = {"fine_threshold": 0.0}  # inference only: every mutual pair, so pruning has work on a short training


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="session")
def data(tmp_path_factory):
    """MATR's reference room (seq-02 and seq-04 train, seq-01 and seq-03 test) with slic segments and edges."""
    return make_reference_data(tmp_path_factory.mktemp("hgi2p_data"), segmenter="slic")


@pytest.fixture(scope="session")
def train_samples(data):
    return list(SampleReader(data, splits=["train"]))


@pytest.fixture(scope="session")
def test_samples(data):
    return list(SampleReader(data, splits=["test"]))


def _config(**values) -> HgI2PConfig:
    return from_mapping(HgI2PConfig, values, "test")


@pytest.fixture(scope="session")
def trained(train_samples, tmp_path_factory):
    """The tiny preset trained for 16 epochs (336 steps) on the 24 training samples (one fragment held out)."""
    workdir = tmp_path_factory.mktemp("hgi2p_model")
    method = HgI2P(_config(**TRAIN))
    method.fit(train_samples, FIT, workdir)
    return method, workdir


def _loaded(workdir, **inference) -> HgI2P:
    """The trained model under other inference-only settings, loaded from the same workdir."""
    method = HgI2P(_config(**TRAIN, **RELAXED, **inference))
    method.load(workdir)
    return method


def _view(sample) -> SampleView:
    return SampleView(view_fields(sample, {"segments"}))


def _prior(sample) -> np.ndarray:
    return perturb_pose(sample.T_cam_from_cloud, 5.0, 0.1, np.random.default_rng(1))


def _pairs(prediction) -> set[tuple]:
    return {tuple(p) + tuple(q) for p, q in zip(prediction.pixels.tolist(), prediction.points.tolist())}


@pytest.fixture(scope="module")
def batch(train_samples):
    config = _config(**NOISE)
    return config, collate([HgTrainingPairs(train_samples, [0], config, seed=0)[0]])


# ---------------------------------------------------------------- stages and gradients


def test_every_stage_has_the_expected_shapes_and_finite_values(batch):
    cfg, b = batch
    torch.manual_seed(0)
    model = HgI2PModel(cfg)
    m, n = b.prior_mask.shape
    assert 5 < m <= cfg.max_regions and 5 < n <= cfg.max_regions and 0 < b.prior_mask.mean() < 1
    assert b.pixel_region.shape == (cfg.image_height * cfg.image_width,) and b.point_region.shape == (cfg.max_points,)
    assert b.edge_target.shape == (m, n) and (b.edge_target > 0).sum() > m  # GT edges of the kept regions
    f = super(HgI2PModel, model).forward(b)
    v2d, v3d, raw = model.mine_edges(f.pixels, f.points, b)
    assert v2d.shape == (m, cfg.fine_dim) and v3d.shape == (n, cfg.fine_dim)
    torch.testing.assert_close(v2d.norm(dim=1), torch.ones(m))
    assert raw.shape == (m, n) and torch.isfinite(raw).all() and (raw[b.prior_mask == 0] == 0).all() and 0 < float(raw.detach().max()) < 1
    pixels, points = model.adapt(f.pixels, f.points, v2d, v3d, raw / raw.sum(1, keepdim=True).clamp(min=1e-8), b)
    assert pixels.shape == f.pixels.shape and points.shape == f.points.shape and torch.isfinite(pixels).all() and torch.isfinite(points).all()
    torch.testing.assert_close(pixels.norm(dim=1), torch.ones(len(pixels)))
    refined = model.he_pixel_ok & (b.pixel_region >= 0)
    assert not torch.allclose(pixels[refined], f.pixels[refined])
    torch.testing.assert_close(pixels[~refined], f.pixels[~refined])  # outside the refined pixels: as MATR's (re-normalised)
    losses = model.losses(b)
    assert set(losses) == {"loss", "corr", "coarse", "fine", "edge"} and all(torch.isfinite(v) and v > 0 for v in losses.values())
    torch.testing.assert_close(losses["loss"], losses["corr"] + cfg.lambda1 * losses["edge"])
    matches, timings = model.match(b)
    assert {"backbones", "coarse_matching", "mp_mining", "he_adapting", "fine_matching"} <= set(timings)
    edges = matches.extras["edges"]
    assert edges.shape == (m, n) and (edges[b.prior_mask == 0] == 0).all() and 0 < float(edges.max()) < 1  # the raw E^, predicted IoUs


def test_the_official_fidelity_runs_every_stage_of_hgi2p(train_samples):
    # MATR's switches under hgi2p: official layers, losses and matching, the stored cloud frame, grey input
    cfg = _config(**NOISE, fidelity="official", neighbor_limits=[20, 24, 28])
    assert (cfg.input_color, cfg.cloud_frame, cfg.coarse_topk, cfg.fine_topk) == (False, "stored", 3, 1)
    b = collate([HgTrainingPairs(train_samples, [0], cfg, seed=0)[0]])
    assert b.image.shape[1] == 1 and b.feats.shape[1] == 1
    torch.manual_seed(0)
    model = HgI2PModel(cfg)
    losses = model.losses(b)
    assert all(torch.isfinite(v) and v > 0 for v in losses.values())
    losses["loss"].backward()
    assert model.backbone2d.stem_skip.weight.grad is not None and torch.isfinite(model.backbone2d.stem_skip.weight.grad).all()
    matches, timings = model.match(b)
    assert {"mp_mining", "he_adapting", "fine_matching"} <= set(timings) and torch.isfinite(matches.scores).all()


def test_gradients_reach_mp_mining_and_he_adapting(batch):
    cfg, b = batch
    torch.manual_seed(0)
    model = HgI2PModel(cfg)
    model.losses(b)["loss"].backward()
    graph = {name: p for name, p in model.named_parameters() if name.split(".")[0] in ("mp_mining", "he_adapting")}
    assert len(graph) > 10 and [name for name, p in graph.items() if p.grad is None or not (p.grad != 0).any()] == []
    model.zero_grad()
    only_edge = model.losses(b)["edge"]
    only_edge.backward()  # the edge term trains MP-mining (and the backbones under it), never HE-adapting
    assert all(p.grad is not None and (p.grad != 0).any() for n, p in graph.items() if n.startswith("mp_mining"))
    assert all(p.grad is None or not (p.grad != 0).any() for n, p in graph.items() if n.startswith("he_adapting"))


def test_training_switches_change_what_they_should(batch, train_samples):
    cfg, b = batch
    torch.manual_seed(0)
    full = HgI2PModel(cfg)
    state = full.state_dict()
    e1 = HgI2PModel(dataclasses.replace(cfg, mp_paths=("E1",)))
    assert e1.mp_mining.embed.in_features == 1 and full.mp_mining.embed.in_features == 3
    centre = HgI2PModel(dataclasses.replace(cfg, region_feature="centre"))
    centre.load_state_dict(state)
    f = super(HgI2PModel, full).forward(b)
    mean_v2d, _, _ = full.mine_edges(f.pixels, f.points, b)
    centre_v2d, _, _ = centre.mine_edges(f.pixels, f.points, b)
    torch.testing.assert_close(centre_v2d, torch.nn.functional.normalize(f.pixels[b.centre_pixels], dim=1))
    assert not torch.allclose(mean_v2d, centre_v2d)
    no_edge = HgI2PModel(dataclasses.replace(cfg, lambda1=0.0))
    no_edge.load_state_dict(state)
    losses = no_edge.losses(b)
    assert torch.equal(losses["loss"], losses["corr"]) and losses["edge"] > 0
    no_he = HgI2PModel(dataclasses.replace(cfg, beta=0.0))
    no_he.load_state_dict(state)
    assert torch.equal(no_he(b).pixels, f.pixels)  # beta = 0: MATR's fine features
    wide = _config(**NOISE, tau_2d=48.0)  # a mask wide enough to hold GT zeros
    wb = collate([HgTrainingPairs(train_samples, [0], wide, seed=0)[0]])
    assert ((wb.prior_mask > 0) & (wb.edge_target == 0)).any()
    wide_full, paper_loss = HgI2PModel(wide), HgI2PModel(replace(wide, edge_loss="paper"))
    wide_full.load_state_dict(state)
    paper_loss.load_state_dict(state)
    assert wide_full.losses(wb)["edge"] > paper_loss.losses(wb)["edge"]  # "masked": the GT zeros inside the mask count too
    everything = HgI2PModel(dataclasses.replace(cfg, he_pixels="all"))
    assert int(everything.he_pixel_ok.sum()) == 4 * int(full.he_pixel_ok.sum())  # patch_stride 2: a quarter of the pixels
    # the fine loss reads the GT matches whose pixel HE-adapting refined (those fine matching reads)
    refined = full.he_pixel_ok[b.fine_pixels]
    assert 0 < int(refined.sum()) < len(refined)
    features = full(b)
    keep = torch.nonzero(refined).squeeze(1)
    expected = fine_loss(features.pixels[b.fine_pixels[keep]], features.points[b.fine_points[keep]], b.fine_dist_3d[keep][:, keep], b.fine_dist_2d[keep][:, keep], cfg)
    torch.testing.assert_close(full.correspondence_losses(features, b)[1], expected)
    everything.load_state_dict(state)
    every = everything(b)
    torch.testing.assert_close(everything.correspondence_losses(every, b)[1], fine_loss(every.pixels[b.fine_pixels], every.points[b.fine_points], b.fine_dist_3d, b.fine_dist_2d, cfg))


# ---------------------------------------------------------------- training


def test_training_lowers_both_losses_and_logs_every_epoch(trained):
    method, workdir = trained
    log = read_log(workdir)
    assert [r["epoch"] for r in log] == list(range(1, TRAIN["epochs"] + 1))
    first, last = ({k: np.mean([r[k] for r in part]) for k in ("corr", "edge")} for part in (log[:3], log[-3:]))  # epoch means are noisy
    print(f"fixture training, first -> last 3 epochs: corr {first['corr']:.3f} -> {last['corr']:.3f}, edge {first['edge']:.3f} -> {last['edge']:.3f}, val IR {log[-1]['val_ir']:.3f}")
    assert last["corr"] < 0.9 * first["corr"] and last["edge"] < 0.8 * first["edge"]
    assert all(r["train_samples"] == 21 for r in log) and np.isfinite(log[-1]["val_ir"])
    stored = json.loads((workdir / "config.json").read_text())
    assert stored["config"]["prior_noise_deg"] == 5.0 and stored["config"]["mp_paths"] == ["E1", "E2", "E3"]
    final = load_file(str(workdir / "model.safetensors"))
    assert all(torch.equal(final[k], v) for k, v in method.model.state_dict().items())


def test_noprune_is_a_superset_and_reuses_the_trained_model(trained, test_samples):
    _, workdir = trained
    full, noprune = _loaded(workdir), _loaded(workdir, pruning=False)  # no second training: the same workdir loads
    removed = 0
    for s in test_samples[:6]:
        kept, every = _pairs(full.predict(_view(s), _prior(s))), _pairs(noprune.predict(_view(s), _prior(s)))
        assert kept <= every
        removed += len(every) - len(kept)
    assert removed > 0


def test_inference_switches_change_what_they_should(trained, test_samples):
    """On every sample: criterion II keeps 85 %, pruning keeps the union of both criteria, a wider
    delta_rej keeps more under criterion I. delta_rej only acts where a region pose can be formed (without
    one criterion I keeps the linked correspondences whatever delta_rej is), so it must change the answer
    on at least one sample, as the fixed tau_rej must."""
    _, workdir = trained
    switches = {
        "both": {}, "I": {"criterion_2": False}, "II": {"criterion_1": False}, "I_tight": {"criterion_2": False, "delta_rej": 5.0},
        "I_loose": {"criterion_2": False, "delta_rej": 25.0}, "II_fixed": {"criterion_1": False, "tau_rej": "fixed", "tau_rej_fixed": 0.99},
        "none": {"pruning": False},
    }  # fmt: skip
    methods = {name: _loaded(workdir, **values) for name, values in switches.items()}
    delta_acts = tau_acts = False
    for s in test_samples[:6]:
        answers = {name: _pairs(method.predict(_view(s), _prior(s))) for name, method in methods.items()}
        assert answers["both"] == answers["I"] | answers["II"]  # the union of the two criteria
        assert answers["I_tight"] <= answers["I"] <= answers["I_loose"]
        assert len(answers["II"]) == int(np.ceil(0.85 * len(answers["none"])))  # top-k: 85 % of the matches
        delta_acts |= answers["I_tight"] != answers["I_loose"]
        tau_acts |= answers["II_fixed"] != answers["II"]
    assert delta_acts and tau_acts


def test_one_seed_gives_identical_correspondences(train_samples, test_samples, tmp_path):
    runs = []
    for k in range(2):
        method = HgI2P(_config(**QUICK))
        method.fit(train_samples[:6], FIT, tmp_path / f"run{k}")
        runs.append(method)
    for key, value in runs[0].model.state_dict().items():
        assert torch.equal(value, runs[1].model.state_dict()[key]), key
    for method in runs:
        method.model.config = dataclasses.replace(method.config, **RELAXED)
    for s in test_samples[:2]:
        a, b = (m.predict(_view(s), _prior(s)) for m in runs)
        assert len(a.pixels) > 0
        np.testing.assert_array_equal(a.pixels, b.pixels)
        np.testing.assert_array_equal(a.points, b.points)


def test_fine_tuning_starts_from_init_from(trained, train_samples, tmp_path):
    _, workdir = trained
    method = HgI2P(_config(**{**TRAIN, "epochs": 1, "lr": 1e-12}))
    method.fit(train_samples[:4], replace(FIT, init_from=workdir), tmp_path / "tuned")
    start = load_file(str(workdir / "model.safetensors"))
    assert all(torch.allclose(v, start[k], atol=1e-6) for k, v in method.model.state_dict().items())


# ---------------------------------------------------------------- predict: inputs and outputs


def test_predict_reads_no_ground_truth_and_uses_the_prior(trained, test_samples):
    _, workdir = trained
    method = _loaded(workdir)
    s = test_samples[2]
    reference = method.predict(_view(s), _prior(s))
    stripped = replace(s, depth=None, edges=None, T_cam_from_cloud=np.full((4, 4), np.nan))
    again = method.predict(_view(stripped), _prior(s))
    assert _pairs(again) == _pairs(reference)
    with pytest.raises(LeakError):
        _ = _view(s).edges
    far = method.predict(_view(s), perturb_pose(s.T_cam_from_cloud, 30.0, 1.0, np.random.default_rng(0)))
    assert _pairs(far) != _pairs(reference)  # the prior mask (and the region pose's fallback) come from the prior


def test_the_cloud_frame_carries_no_information(trained, test_samples):
    """The cloud moved by a rigid G and the prior by G^-1: the same pixels, their points moved by G
    (regions, prior mask and HC-pruning all live in the prior's camera)."""
    _, workdir = trained
    method = _loaded(workdir)
    s = test_samples[1]
    G = perturb_pose(np.eye(4), 40.0, 3.0, np.random.default_rng(3))
    moved = replace(s, points=transform(G, s.points).astype(np.float32))
    a = method.predict(_view(s), _prior(s))
    b = method.predict(_view(moved), _prior(s) @ invert(G))
    assert len(a.pixels) > 20
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_allclose(b.points, transform(G, a.points), atol=1e-4)


def test_predict_segments_the_query_image_and_times_every_stage(trained, test_samples):
    _, workdir = trained
    s = test_samples[5]
    own, given = _loaded(workdir), _loaded(workdir, segmenter="")
    p, q = own.predict(_view(s), _prior(s)), given.predict(_view(s), _prior(s))
    stages = {"preprocess", "backbones", "coarse_matching", "mp_mining", "he_adapting", "fine_matching", "hc_pruning"}
    assert set(p.timings) == stages | {"segmentation"} and set(q.timings) == stages and all(t > 0 for t in p.timings.values())
    assert _pairs(p) == _pairs(q)  # slic is deterministic: the query's segments are the data's
    edges = p.edges  # the query's slic labels are the data's: the edges are in the GT's ids
    assert len(edges) > 0 and set(edges["i"]) <= set(np.unique(s.seg2d)) and set(edges["j"]) <= set(np.unique(s.seg3d))
    np.testing.assert_array_equal(q.edges, edges)
    other = _loaded(workdir, segmenter="felzenszwalb").predict(_view(s), _prior(s))
    assert other.edges is None  # another segmentation's ids are not the GT edges' ids
    assert p.T_cam_from_cloud is None and p.pixels.dtype == np.float32 and (np.diff(p.scores) <= 0).all()


def test_segmented_data_passes_the_segments_check(data):
    """format_version 2 keeps seg2d (binary) with the samples and seg3d with the clouds, neither with
    Parquet statistics: the check reads their null counts."""
    index = DataIndex(data)
    assert list(index.parts) == [("7scenes", "room01")] and index.has_segments("7scenes", "room01")


def every_pair(seg2d: np.ndarray, seg3d: np.ndarray) -> np.ndarray:
    """Every (seg2d id, seg3d id) pair of a sample's segments as an edge array."""
    i, j = np.meshgrid(np.unique(seg2d[seg2d > 0]), np.unique(seg3d[seg3d >= 0]), indexing="ij")
    return edges_array(i.ravel(), j.ravel(), np.ones(i.size, np.float32))


class EveryPair(Method):
    """Calls every (seg2d id, seg3d id) pair of its view an edge and answers the prior."""

    name = "every-pair"
    inputs = frozenset({"segments"})

    def predict(self, view, prior):
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior, edges=every_pair(view.seg2d, view.seg3d))


METHODS.register(EveryPair)


def test_predicted_edges_cross_the_isolated_worker_and_are_scored(data, test_samples, tmp_path):
    """A run stores the predicted edges with the predictions and scores them from the stored file."""
    run_benchmark(load_protocol("demo"), data, tmp_path / "run", ["every-pair"])
    results = pd.read_parquet(tmp_path / "run" / "results.parquet")
    main = results[results["prior_level"] == "main"].set_index("sample_id")
    assert len(main) == len(test_samples) and not main["isolated"].eq(False).any()
    for s in test_samples:
        expected = edge_precision(every_pair(s.seg2d, s.seg3d), s.edges)
        assert 0 < expected < 1 and main.loc[s.sample_id, "edge_precision"] == pytest.approx(expected)


def test_a_run_on_data_without_segments_stops_before_any_work(tmp_path):
    assert HgI2P.inputs == frozenset({"segments"})
    bare = make_reference_data(tmp_path / "bare")
    with pytest.raises(ConfigError, match="i2pbench segment"):
        run_benchmark(load_protocol("demo"), bare, tmp_path / "run", ["hgi2p"])
    assert not (tmp_path / "run" / "models").exists()
