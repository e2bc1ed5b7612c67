"""`matr` end to end on synthetic rooms: stage shapes, gradients, the data pipeline, a short `tiny`
training (shared by the tests through a session fixture), checkpoints and resume, determinism, what
predict may read, and a trained model against the untrained one and against the prior.

The quality tests (IR, RR on the held-out sequence) use the reference tiny model shipped in
tests/data/matr_tiny: the same code and data, trained for 120 epochs (2520 steps, ~10 minutes)
by `python -m i2pbench.methods.matr.reference tests/data/matr_tiny`, longer than a test can train."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from torch.utils.data import DataLoader

from i2pbench.config import from_mapping
from i2pbench.geometry import invert, perturb_pose, seed_for, transform
from i2pbench.method import FitConfig, LeakError, SampleView, view_fields
from i2pbench.methods.matr import Matr, MatrConfig
from i2pbench.methods.matr import train as train_module
from i2pbench.methods.matr.checkpoint import WorkdirMismatch, read_log
from i2pbench.methods.matr.data import TrainingPairs, collate, prepare_training_pair
from i2pbench.methods.matr.model import MatrModel
from i2pbench.methods.matr.reference import REFERENCE_FIT
from i2pbench.methods.matr.train import build_training, fragment_of, split_by_fragment, training_seed
from i2pbench.metrics import inlier_ratio_3d, registration_rmse
from i2pbench.pose import estimate_pose
from i2pbench.reader import SampleReader

FIT = FitConfig(protocol="test", cell="matr", seed=0)
TRAIN = {"epochs": 12}  # the tiny preset, a little longer than its default
QUICK = {"epochs": 2, "max_points": 800, "val_max_samples": 1}  # resume and determinism runs
REFERENCE = Path(__file__).parent / "data" / "matr_tiny"
RR_THRESHOLD_M = 0.05
PNP_SETTING = "fast"  # MAGSAC++ and refinement; see test_trained_model_registers_more_pairs_than_the_prior
IR_RADIUS_M = 0.05


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="session")
def data(matr_reference_data):
    """The reference data (conftest: one room, 24 train and 24 test samples at 160x120)."""
    return matr_reference_data


@pytest.fixture(scope="session")
def train_samples(data):
    return list(SampleReader(data, splits=["train"]))


@pytest.fixture(scope="session")
def test_samples(data):
    return list(SampleReader(data, splits=["test"]))


@pytest.fixture(scope="session")
def trained(train_samples, tmp_path_factory):
    """The tiny preset trained on the 12 samples of seq-02 (one fragment held out for validation)."""
    workdir = tmp_path_factory.mktemp("matr_model")
    method = Matr(from_mapping(MatrConfig, TRAIN, "test"))
    method.fit([s for s in train_samples if s.sequence == "seq-02"], FIT, workdir)
    return method, workdir


@pytest.fixture(scope="session")
def reference():
    """The shipped reference tiny model (module docstring), loaded through the method."""
    stored = json.loads((REFERENCE / "config.json").read_text())
    method = Matr(from_mapping(MatrConfig, stored["config"], str(REFERENCE)))
    method.load(REFERENCE)
    return method


@pytest.fixture(scope="module")
def batch(train_samples):
    config = MatrConfig()
    return config, collate([prepare_training_pair(train_samples[0], config, np.random.default_rng(0), augment=True)])


# ---------------------------------------------------------------- stages, gradients, pipeline


def test_every_stage_has_the_expected_shapes_and_finite_values(batch):
    cfg, b = batch
    model = MatrModel(cfg)
    img_coarse, img_fine, pcd_coarse, pcd_fine = model.backbones(b)
    n_points, n_nodes = len(b.feats), len(b.pyramid.points[-1])
    assert img_coarse.shape == (1, 4 * cfg.image_base_channels, cfg.image_height // 8, cfg.image_width // 8)
    assert img_fine.shape == (1, cfg.fine_dim, cfg.image_height, cfg.image_width)
    assert pcd_coarse.shape == (n_nodes, cfg.point_init_dim * 2**cfg.num_stages) and pcd_fine.shape == (n_points, cfg.fine_dim)
    patches, nodes = model.fuse(img_coarse, pcd_coarse, b.pyramid.points[-1])
    rows, cols = cfg.coarse_grid
    assert patches.shape == (sum(rows * cols // 4**level for level in range(cfg.patch_levels)), cfg.transformer_dim)
    assert nodes.shape == (n_nodes, cfg.transformer_dim)
    for x in (img_coarse, img_fine, pcd_coarse, pcd_fine, patches, nodes):
        assert torch.isfinite(x).all()
    torch.testing.assert_close(patches.norm(dim=1), torch.ones(len(patches)))
    losses = model.losses(b)
    assert all(torch.isfinite(v) and v > 0 for v in losses.values())
    assert n_points == cfg.max_points and 0 < n_nodes < n_points and b.node_valid.sum() > 10
    assert len(b.coarse_patches) > 50 and len(b.fine_pixels) == cfg.fine_loss_samples


def test_every_parameter_gets_a_gradient(batch):
    cfg, b = batch
    model = MatrModel(cfg)
    model.losses(b)["loss"].backward()
    missing = [name for name, p in model.named_parameters() if p.grad is None or not (p.grad != 0).any()]
    assert missing == []
    modules = {name.split(".")[0] for name, _ in model.named_parameters()}
    assert modules == {"backbone2d", "backbone3d", "transformer", "patch_pyramid"}


def test_dataloader_workers_give_the_same_pairs(train_samples):
    cfg = MatrConfig(max_points=500)
    dataset = TrainingPairs(train_samples, [0, 5], cfg, seed=3)
    dataset.set_epoch(2)
    plain = list(DataLoader(dataset, batch_size=1, collate_fn=collate, num_workers=0))
    workers = list(DataLoader(dataset, batch_size=1, collate_fn=collate, num_workers=1))
    for a, b in zip(plain, workers):
        torch.testing.assert_close(a.feats, b.feats)
        torch.testing.assert_close(a.pyramid.points[0], b.pyramid.points[0])
        assert torch.equal(a.fine_pixels, b.fine_pixels) and torch.equal(a.coarse_nodes, b.coarse_nodes)
    dataset.set_epoch(3)  # another epoch: another augmentation
    assert not torch.equal(collate([dataset[0]]).pyramid.points[0], plain[0].pyramid.points[0])


def test_augmentation_keeps_the_ground_truth_consistent(train_samples):
    # The augmented cloud with the compensated pose lands on the same camera points: the GT matches of
    # an augmented pair lie as close in 3D as those of the plain pair.
    cfg = MatrConfig(aug_noise_m=0.0)
    for augment in (False, True):
        pair = prepare_training_pair(train_samples[1], cfg, np.random.default_rng(4), augment)
        assert np.median(np.diag(pair.truth.dist_3d)) < 0.015 and len(pair.truth.pixels) == cfg.fine_loss_samples


def test_validation_holds_out_whole_fragments(train_samples):
    fragments = [fragment_of(s) for s in train_samples]
    train, val = split_by_fragment(fragments, 0.1)
    assert len(set(fragments)) == 8 and len(val) == 3 and len(train) == 21
    assert not {fragments[k] for k in train} & {fragments[k] for k in val}
    assert split_by_fragment(fragments[:3], 0.5) == ([0, 1, 2], [])  # one fragment: nothing held out


# ---------------------------------------------------------------- training


def test_training_lowers_both_losses_and_logs_every_epoch(trained):
    method, workdir = trained
    log = read_log(workdir)
    assert [r["epoch"] for r in log] == list(range(1, TRAIN["epochs"] + 1))
    first, last = log[0], log[-1]
    print(f"fixture training: coarse {first['coarse']:.3f} -> {last['coarse']:.3f}, fine {first['fine']:.3f} -> {last['fine']:.3f}, val IR {last['val_ir']:.3f}")
    assert last["coarse"] < 0.9 * first["coarse"] and last["fine"] < 0.9 * first["fine"]
    assert all(r["seconds"] > 0 and r["train_samples"] == 9 and r["val_samples"] == 3 for r in log)
    assert np.isfinite(last["val_ir"])
    stored = json.loads((workdir / "config.json").read_text())
    assert stored["config"]["epochs"] == TRAIN["epochs"] and stored["config"]["image_width"] == 160
    assert len(list((workdir / "checkpoints").glob("epoch-*.pt"))) == 2
    state = torch.load(sorted((workdir / "checkpoints").glob("epoch-*.pt"))[-1], weights_only=True)
    assert state["epoch"] == TRAIN["epochs"] and set(state) >= {"model", "optimizer", "scheduler"}
    final = load_file(str(workdir / "model.safetensors"))
    assert all(torch.equal(final[k], v) for k, v in method.model.state_dict().items())


def prior_of(sample, rotation_deg: float = 10.0, translation_m: float = 0.2) -> np.ndarray:
    """The pose prior a run would hand over (the GT moved by exactly the noise), seeded by the sample id."""
    return perturb_pose(sample.T_cam_from_cloud, rotation_deg, translation_m, np.random.default_rng(seed_for(sample.sample_id, 7)))


def _inlier_ratios(method, samples) -> list[float]:
    """IR (3D, 5 cm) of the method's correspondences per sample (NaN without correspondences)."""
    irs = []
    for s in samples:
        p = method.predict(SampleView(view_fields(s, set())), prior_of(s))
        irs.append(inlier_ratio_3d(p.pixels, p.points, s.depth_m, s.intrinsics, s.T_cam_from_cloud, IR_RADIUS_M) if len(p.pixels) else float("nan"))
    return irs


def test_the_reference_model_was_trained_on_this_data(reference):
    log = read_log(REFERENCE)
    assert [r["epoch"] for r in log] == list(range(1, reference.config.epochs + 1))
    assert log[-1]["coarse"] < 0.8 * log[0]["coarse"] and log[-1]["fine"] < 0.8 * log[0]["fine"]
    assert log[-1]["train_samples"] == 21  # the 24 training samples less the held-out fragment


def test_trained_model_has_a_clearly_higher_ir_than_the_untrained_one(reference, test_samples):
    method = reference
    # The same inference settings for both, with the fine threshold relaxed so that the untrained
    # model's (untrained-similarity) matches come out too; an inference-only change: no retraining.
    relaxed = replace(method.config, fine_threshold=0.0)
    ours = Matr(relaxed)
    ours.model = method.model
    untrained = Matr(relaxed)
    untrained.model, _, _ = build_training(relaxed, training_seed(relaxed, REFERENCE_FIT.seed), torch.device("cpu"))
    untrained.model.eval()
    ir_ours = np.nanmean(_inlier_ratios(ours, test_samples))
    ir_untrained = np.nanmean(_inlier_ratios(untrained, test_samples))
    print(f"held-out IR: trained {ir_ours:.3f}, untrained {ir_untrained:.3f}")
    assert ir_ours > 2 * ir_untrained and ir_ours > ir_untrained + 0.05


def test_trained_model_registers_more_pairs_than_the_prior(reference, test_samples):
    # Measured with the shipped model: 2 of 24 held-out pairs under 5 cm with the `fast` PnP setting
    # (2 with `reference` too); the prior at 10 deg / 20 cm registers none.
    registered, prior_registered, irs = [], [], []
    for s in test_samples:
        p = reference.predict(SampleView(view_fields(s, set())), prior_of(s))
        irs.append(inlier_ratio_3d(p.pixels, p.points, s.depth_m, s.intrinsics, s.T_cam_from_cloud, IR_RADIUS_M))
        pose = estimate_pose(p.pixels, p.points, s.intrinsics, PNP_SETTING, seed_for(s.sample_id))
        registered.append(pose.success and registration_rmse(s.points, s.T_cam_from_cloud, pose.T) < RR_THRESHOLD_M)
        prior = perturb_pose(s.T_cam_from_cloud, 10.0, 0.2, np.random.default_rng(seed_for(s.sample_id)))
        prior_registered.append(registration_rmse(s.points, s.T_cam_from_cloud, prior) < RR_THRESHOLD_M)
    rr, prior_rr = np.mean(registered), np.mean(prior_registered)
    print(f"held-out: RR {rr:.3f} (prior {prior_rr:.3f}), IR {np.nanmean(irs):.3f} over {len(test_samples)} samples")
    assert rr > prior_rr


# ---------------------------------------------------------------- checkpoints, resume, determinism


def test_checkpoint_round_trip_gives_identical_outputs(trained, test_samples):
    method, workdir = trained
    loaded = Matr(method.config)
    loaded.load(workdir)
    for s in test_samples[:3]:
        a, b = method.predict(SampleView(view_fields(s, set())), prior_of(s)), loaded.predict(SampleView(view_fields(s, set())), prior_of(s))
        assert len(a.pixels) > 0
        np.testing.assert_array_equal(a.pixels, b.pixels)
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.scores, b.scores)


def test_inference_only_change_loads_the_same_training(trained, test_samples):
    method, workdir = trained
    fewer = Matr(replace(method.config, topk=20))
    fewer.load(workdir)  # same training key: no retraining asked for
    full = method.predict(SampleView(view_fields(test_samples[0], set())), prior_of(test_samples[0]))
    top = fewer.predict(SampleView(view_fields(test_samples[0], set())), prior_of(test_samples[0]))
    assert len(full.pixels) > 20 and len(top.pixels) == 20
    np.testing.assert_array_equal(top.pixels, full.pixels[:20])
    with pytest.raises(WorkdirMismatch):
        Matr(replace(method.config, lr=5e-4)).load(workdir)
    with pytest.raises(WorkdirMismatch):
        Matr(replace(method.config, lr=5e-4)).fit([], FIT, workdir)


@pytest.fixture(scope="module")
def quick_runs(train_samples, tmp_path_factory, monkeypatch_module):
    """Three 2-epoch trainings on 6 samples: two plain ones, and one interrupted after its first
    epoch and then resumed by a second fit on the same workdir."""
    samples = train_samples[:6]
    config = from_mapping(MatrConfig, QUICK, "test")
    runs = {}
    for name in ("a", "b"):
        runs[name] = Matr(config)
        runs[name].workdir = tmp_path_factory.mktemp(f"quick_{name}")
        runs[name].fit(samples, FIT, runs[name].workdir)
    resumed = Matr(config)
    resumed.workdir = tmp_path_factory.mktemp("quick_resumed")
    real_run_epoch = train_module.run_epoch

    def interrupted(model, loader, optimizer, device, epoch):
        if epoch == 1:
            raise KeyboardInterrupt("simulated interruption")
        return real_run_epoch(model, loader, optimizer, device, epoch)

    monkeypatch_module.setattr(train_module, "run_epoch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        resumed.fit(samples, FIT, resumed.workdir)
    runs["log_at_interruption"] = read_log(resumed.workdir)
    runs["model_at_interruption"] = (resumed.workdir / "model.safetensors").exists()
    monkeypatch_module.setattr(train_module, "run_epoch", real_run_epoch)
    resumed.fit(samples, FIT, resumed.workdir)
    runs["resumed"] = resumed
    return runs


@pytest.fixture(scope="module")
def monkeypatch_module():
    patch = pytest.MonkeyPatch()
    yield patch
    patch.undo()


def test_an_interrupted_training_resumes_at_its_epoch(quick_runs):
    assert [r["epoch"] for r in quick_runs["log_at_interruption"]] == [1]
    assert not quick_runs["model_at_interruption"]
    resumed = quick_runs["resumed"]
    assert [r["epoch"] for r in read_log(resumed.workdir)] == [1, 2]
    for k, v in quick_runs["a"].model.state_dict().items():
        assert torch.equal(v, resumed.model.state_dict()[k]), k  # exactly where an uninterrupted run ends


def test_one_seed_gives_identical_weights_and_correspondences(quick_runs, test_samples):
    a, b = quick_runs["a"], quick_runs["b"]
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k
    relaxed = dataclasses.replace(a.config, fine_threshold=0.0)
    a.model.config = b.model.config = relaxed
    for s in test_samples[:2]:
        pa, pb = a.predict(SampleView(view_fields(s, set())), prior_of(s)), b.predict(SampleView(view_fields(s, set())), prior_of(s))
        assert len(pa.pixels) > 0
        np.testing.assert_array_equal(pa.pixels, pb.pixels)
        np.testing.assert_array_equal(pa.points, pb.points)
    other = Matr(dataclasses.replace(a.config, seed=1))
    other.model, _, _ = build_training(other.config, training_seed(other.config, 0), torch.device("cpu"))
    assert not torch.equal(next(other.model.parameters()), next(a.model.parameters()))


def test_fine_tuning_starts_from_init_from(train_samples, tmp_path):
    """A fine-tuning cell's fit starts from the named folder's weights (here at lr ~ 0: it ends there)."""
    stored = json.loads((REFERENCE / "config.json").read_text())["config"]
    method = Matr(from_mapping(MatrConfig, {**stored, "epochs": 1, "lr": 1e-12, "val_max_samples": 1}, "test"))
    method.fit(train_samples[:4], replace(FIT, init_from=REFERENCE), tmp_path / "tuned")
    start = load_file(str(REFERENCE / "model.safetensors"))
    assert all(torch.allclose(v, start[k], atol=1e-6) for k, v in method.model.state_dict().items())
    fresh = Matr(method.config)
    fresh.fit(train_samples[:4], FIT, tmp_path / "fresh")
    assert not all(torch.allclose(v, start[k], atol=1e-6) for k, v in fresh.model.state_dict().items())


# ---------------------------------------------------------------- predict: inputs and outputs


def test_predict_reads_only_the_image_points_colours_and_prior(trained, test_samples):
    method, _ = trained
    s = test_samples[2]
    reference = method.predict(SampleView(view_fields(s, set())), prior_of(s))
    stripped = replace(s, depth=None, seg2d=None, seg3d=None, edges=None, T_cam_from_cloud=np.full((4, 4), np.nan))
    again = method.predict(SampleView(view_fields(stripped, set())), prior_of(s))  # the same prior, no GT anywhere
    np.testing.assert_array_equal(reference.pixels, again.pixels)
    np.testing.assert_array_equal(reference.points, again.points)
    elsewhere = method.predict(SampleView(view_fields(s, set())), prior_of(s, 30.0, 1.0))  # the cloud seen from another camera
    assert not np.array_equal(reference.points, elsewhere.points)
    with pytest.raises(LeakError):
        _ = SampleView(view_fields(s, set())).T_cam_from_cloud


def test_the_cloud_frame_carries_no_information(reference, test_samples):
    """The cloud moved by a rigid G and the prior by G^-1 (the same camera): the same pixels, their
    points moved by G; the stored frame of a cloud says nothing the prior does not."""
    s = test_samples[1]
    G = perturb_pose(np.eye(4), 40.0, 3.0, np.random.default_rng(3))
    moved = replace(s, points=transform(G, s.points).astype(np.float32))
    a = reference.predict(SampleView(view_fields(s, set())), prior_of(s))
    b = reference.predict(SampleView(view_fields(moved, set())), prior_of(s) @ invert(G))
    assert len(a.pixels) > 100
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_allclose(b.points, transform(G, a.points), atol=1e-4)


def test_prediction_format(trained, test_samples):
    method, _ = trained
    s = test_samples[4]
    p = method.predict(SampleView(view_fields(s, set())), prior_of(s))
    assert p.T_cam_from_cloud is None and p.sample_id == s.sample_id
    assert p.pixels.dtype == np.float32 and p.points.dtype == np.float32 and p.scores.dtype == np.float32
    assert len(p.pixels) > 0 and (p.pixels >= -0.5).all() and (p.pixels[:, 0] <= s.width - 0.5).all() and (p.pixels[:, 1] <= s.height - 0.5).all()
    rows = {tuple(x) for x in s.points.tolist()}
    assert all(tuple(x) in rows for x in p.points.tolist())  # every point is a row of the input cloud
    assert (np.diff(p.scores) <= 0).all() and (p.scores > method.config.fine_threshold).all()
    assert set(p.timings) == {"preprocess", "backbones", "coarse_matching", "fine_matching"} and all(t > 0 for t in p.timings.values())


def test_an_empty_cloud_gives_no_correspondences(trained, test_samples):
    method, _ = trained
    s = replace(test_samples[0], points=np.zeros((0, 3), np.float32), colors=np.zeros((0, 3), np.uint8))
    p = method.predict(SampleView(view_fields(s, set())), prior_of(s))
    assert p.pixels.shape == (0, 2) and p.points.shape == (0, 3)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_a_cpu_trained_model_predicts_on_cuda(trained, test_samples):
    method, workdir = trained
    gpu = Matr(method.config)
    gpu.device = "cuda"
    gpu.load(workdir)
    p = gpu.predict(SampleView(view_fields(test_samples[0], set())), prior_of(test_samples[0]))
    ref = method.predict(SampleView(view_fields(test_samples[0], set())), prior_of(test_samples[0]))
    assert abs(len(p.pixels) - len(ref.pixels)) <= 0.05 * len(ref.pixels)
