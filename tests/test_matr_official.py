"""`matr` with fidelity "official" computes the official 2D3D-MATR model's function: the official
code's state dict (tests/data/matr_official, README there) loads through the documented name map
(methods/matr/official.py) and every stage reproduces the official outputs on the same inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file as load_numpy
from safetensors.torch import load_file

from i2pbench.methods.matr.backbone3d import PyramidTensors
from i2pbench.methods.matr.config import MatrConfig
from i2pbench.methods.matr.data import MatrBatch, patch_validity
from i2pbench.methods.matr.matching import coarse_match
from i2pbench.methods.matr.model import MatrModel
from i2pbench.methods.matr.official import project_state, read_official_checkpoint
from i2pbench.methods.matr.pointcloud import calibrate_neighbor_limits, partition_to_nodes, radius_weights

FIXTURE = Path(__file__).parent / "data" / "matr_official"
TOLERANCE = 1e-4
STAGES = 4

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def fixture_config(**changes) -> MatrConfig:
    """The paper preset at the fixture's sizes (its README): 320x240, 16/32/32/64 channels."""
    inputs = load_numpy(str(FIXTURE / "inputs.safetensors"))
    sizes = {"image_width": 320, "image_height": 240, "image_base_channels": 16, "fine_dim": 32, "point_init_dim": 32, "transformer_dim": 64}
    return MatrConfig(preset="paper", neighbor_limits=tuple(int(n) for n in inputs["neighbor_limits"]), **sizes, **changes)


def official_model(config: MatrConfig) -> MatrModel:
    model = MatrModel(config)
    state = project_state(load_file(str(FIXTURE / "official_state.safetensors")))
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    model.load_state_dict({**state, "neighbor_limits": model.neighbor_limits}, strict=True)
    return model.eval()


def fixture_batch(config: MatrConfig) -> MatrBatch:
    """The fixture's inputs and its official point pyramid as a batch (node partition and patch mask
    from the project's code)."""
    x = load_numpy(str(FIXTURE / "inputs.safetensors"))
    pts = [x[f"points_{s}"] for s in range(STAGES)]
    up = [x[f"upsampling_{s}"].astype(np.int64) for s in range(STAGES - 1)]
    pyramid = PyramidTensors(
        [torch.from_numpy(p) for p in pts],
        [torch.from_numpy(x[f"neighbors_{s}"].astype(np.int64)) for s in range(STAGES)],
        [torch.from_numpy(x[f"subsampling_{s}"].astype(np.int64)) for s in range(STAGES - 1)],
        [torch.from_numpy(u) for u in up],
        [torch.from_numpy(radius_weights(pts[s], pts[s + 1], up[s])) for s in range(STAGES - 1)],
    )  # fmt: skip
    nodes = partition_to_nodes(pts[0], pts[-1], config.points_per_node, config.min_node_size)
    image = torch.from_numpy(x["image"])[None, None]
    return MatrBatch(image, torch.from_numpy(x["feats"]), pyramid, torch.from_numpy(nodes.patches), torch.from_numpy(nodes.valid),
                     patch_valid=torch.from_numpy(patch_validity(x["depth"], config)))  # fmt: skip


@pytest.fixture(scope="module")
def run():
    """(official outputs, the project's stage outputs, its matches) on the fixture."""
    config = fixture_config()
    model, batch = official_model(config), fixture_batch(config)
    fused = {}
    model.transformer.register_forward_hook(lambda m, i, o: fused.update(img=o[0], pcd=o[1]))
    with torch.no_grad():
        img_coarse, img_fine, pcd_coarse, pcd_fine = model.backbones(batch)
        features = model(batch)
        matches, _ = model.match(batch)
    ours = {"img_coarse_raw": img_coarse[0], "img_fine_raw": img_fine[0].flatten(1).t(), "pcd_coarse_raw": pcd_coarse, "pcd_fine_raw": pcd_fine,
            "img_fused": fused["img"], "pcd_fused": fused["pcd"], "img_feats_c": features.patches, "pcd_feats_c": features.nodes}  # fmt: skip
    return load_file(str(FIXTURE / "outputs.safetensors")), ours, matches, batch


def close(ours: torch.Tensor, theirs: torch.Tensor, stage: str) -> None:
    worst = float((ours - theirs).abs().max())
    print(f"{stage}: max abs diff {worst:.2e}")
    assert worst <= TOLERANCE, f"{stage}: off by {worst:.2e} (tolerance {TOLERANCE})"


def test_the_name_map_covers_every_official_tensor_with_its_shape():
    model = MatrModel(fixture_config())
    official = project_state(load_file(str(FIXTURE / "official_state.safetensors")))
    ours = model.state_dict()
    assert set(ours) - set(official) == {"neighbor_limits"} and set(official) <= set(ours)
    assert all(ours[k].shape == v.shape for k, v in official.items())


def test_the_backbones_give_the_official_features(run):
    theirs, ours, _, _ = run
    close(ours["img_coarse_raw"], theirs["img_coarse_raw"], "image coarse map (1/8)")
    close(ours["img_fine_raw"][theirs["img_fine_rows"].long()], theirs["img_fine_raw_rows"], "image fine map")
    close(ours["pcd_coarse_raw"], theirs["pcd_coarse_raw"], "node features")
    close(ours["pcd_fine_raw"], theirs["pcd_fine_raw"], "fine point features")


def test_the_transformer_and_patch_pyramid_give_the_official_coarse_features(run):
    theirs, ours, _, _ = run
    close(ours["img_fused"], theirs["img_fused"], "patch tokens after the transformer")
    close(ours["pcd_fused"], theirs["pcd_fused"], "node tokens after the transformer")
    close(ours["img_feats_c"], theirs["img_feats_c"], "normalised patch features, all levels")
    close(ours["pcd_feats_c"], theirs["pcd_feats_c"], "normalised node features")


def test_the_node_partition_is_the_official_one(run):
    theirs, _, _, batch = run
    sizes = theirs["node_sizes"].numpy()
    assert np.array_equal(sizes, np.bincount(np.argmin(np.linalg.norm(batch.pyramid.points[0][:, None] - batch.pyramid.points[-1][None], axis=-1), 1), minlength=len(sizes)))
    ours, official = batch.node_patches.numpy(), theirs["node_knn_indices"].numpy()
    n = len(batch.feats)
    assert all(set(ours[i][ours[i] < n]) == set(official[i][official[i] < n]) for i in range(len(official)))
    assert np.array_equal(batch.node_valid.numpy(), sizes > 5)


def test_coarse_and_fine_matches_are_the_official_ones(run):
    theirs, _, matches, batch = run
    ours_coarse = set(zip(*[x.tolist() for x in _coarse(run)]))
    assert ours_coarse == set(zip(theirs["img_node_corr_indices"].tolist(), theirs["pcd_node_corr_indices"].tolist()))
    assert (~batch.patch_valid).sum() > 0  # the fixture's depth hole masks some patches
    official = {(int(p), int(q)): float(s) for p, q, s in zip(theirs["img_corr_indices"], theirs["pcd_corr_indices"], theirs["corr_scores"])}
    ours = {(int(p), int(q)): float(s) for p, q, s in zip(matches.pixels, matches.points, matches.scores)}
    assert len(official) > 20 and set(ours) == set(official)
    assert max(abs(ours[k] - official[k]) for k in official) <= TOLERANCE


def _coarse(run):
    _, ours, _, batch = run
    cfg = fixture_config()
    return coarse_match(ours["img_feats_c"], ours["pcd_feats_c"], batch.node_valid, cfg.coarse_topk, cfg.coarse_threshold, cfg.coarse_min_pairs, batch.patch_valid)


def test_neighbour_limits_are_calibrated_as_the_official_code_does():
    x = load_numpy(str(FIXTURE / "inputs.safetensors"))
    clouds = [x[f"calibration_points_{j}"] for j in range(3)]
    assert calibrate_neighbor_limits(clouds, STAGES, 0.025, 2.5) == tuple(int(n) for n in x["neighbor_limits"])


# ---------------------------------------------------------------- project fidelity stays as it was

TINY = Path(__file__).parent / "data" / "matr_tiny"
PINNED = FIXTURE / "tiny_pinned_predictions.npz"


def tiny_predictions() -> dict[str, np.ndarray]:
    """The shipped tiny model (fidelity project) on fixed synthetic inputs, with the sha256 of its weights."""
    import hashlib
    import json

    from i2pbench.config import from_mapping
    from i2pbench.methods.matr.inference import correspondences
    from i2pbench.methods.matr.method import Matr

    method = Matr(from_mapping(MatrConfig, json.loads((TINY / "config.json").read_text())["config"], str(TINY)))
    method.load(TINY)
    rng = np.random.default_rng(7)
    image = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    points = (rng.random((4000, 3)) * [3, 2, 1] + [-1.5, -1, 1.5]).astype(np.float32)
    colors = (rng.random((4000, 3)) * 255).astype(np.uint8)
    found = correspondences(method.model, "pin", image, points, colors, torch.device("cpu"), np.eye(4))
    sha = hashlib.sha256((TINY / "model.safetensors").read_bytes()).hexdigest()
    return {"pixels": found.pixels, "points": found.points, "scores": found.scores, "weights_sha256": np.array(sha)}


def test_the_tiny_reference_model_predicts_exactly_what_it_did_before_the_fidelity_switch():
    pinned = np.load(PINNED)
    now = tiny_predictions()
    assert str(now["weights_sha256"]) == str(pinned["weights_sha256"]), (
        f"tests/data/matr_tiny holds other weights than {PINNED.name} was made with: regenerate it (python tests/test_matr_official.py)"
    )
    assert len(now["pixels"]) > 50
    for key in ("pixels", "points", "scores"):
        assert np.array_equal(now[key], pinned[key]), f"tiny model {key} changed"


def test_an_official_checkpoint_file_loads_and_predicts(tmp_path):
    config = fixture_config()
    official = load_file(str(FIXTURE / "official_state.safetensors"))
    path = tmp_path / "2d3dmatr-7scenes.pth"
    torch.save({"model": {f"module.{k}": v.float() for k, v in official.items()}, "metadata": {"epoch": 20, "total_steps": 1}}, path)
    model = MatrModel(config)
    model.load_state_dict({**project_state(read_official_checkpoint(path)), "neighbor_limits": model.neighbor_limits})
    with torch.no_grad():
        matches, _ = model.eval().match(fixture_batch(config))
    theirs = load_file(str(FIXTURE / "outputs.safetensors"))
    assert set(zip(matches.pixels.tolist(), matches.points.tolist())) == set(zip(theirs["img_corr_indices"].tolist(), theirs["pcd_corr_indices"].tolist()))


def test_fit_with_weights_imports_the_official_checkpoint_and_the_method_predicts(tmp_path):
    from i2pbench.methods.matr.checkpoint import check_or_write_config
    from i2pbench.methods.matr.inference import correspondences
    from i2pbench.methods.matr.method import Matr
    from i2pbench.methods.matr.train import MATR_RECIPE, import_official

    path = tmp_path / "official.pth"
    torch.save({"model": {k: v.float() for k, v in load_file(str(FIXTURE / "official_state.safetensors")).items()}}, path)
    config = fixture_config(weights=str(path))
    check_or_write_config(tmp_path / "work", config)
    import_official(config, tmp_path / "work", torch.device("cpu"), MATR_RECIPE)
    method = Matr(config)
    method.load(tmp_path / "work")
    assert method.model.config.neighbor_limits == config.neighbor_limits
    x = load_numpy(str(FIXTURE / "inputs.safetensors"))
    image = np.repeat(((x["image"] - x["image"].min()) * 255).astype(np.uint8)[..., None], 3, 2)
    found = correspondences(method.model, "fixture", image, x["points"], np.zeros((len(x["points"]), 3), np.uint8), torch.device("cpu"), None)
    assert len(found.pixels) > 0 and np.isfinite(found.scores).all() and found.points.shape[1] == 3


class _Code:  # a pickled object: torch.load(weights_only=True) must refuse it
    pass


def test_a_checkpoint_with_pickled_code_is_refused_by_name(tmp_path):
    path = tmp_path / "pickled.pth"
    torch.save({"model": {"w": torch.zeros(1)}, "trainer": _Code()}, path)
    with pytest.raises(ValueError, match="pickled.pth: refused, the checkpoint needs pickled code"):
        read_official_checkpoint(path)
    with pytest.raises(ValueError, match="not a 2D3D-MATR checkpoint"):
        torch.save([1, 2], tmp_path / "list.pth")
        read_official_checkpoint(tmp_path / "list.pth")


if __name__ == "__main__":  # regenerate the pin of the tiny model's predictions (after retraining it)
    torch.set_num_threads(1)
    np.savez(PINNED, **tiny_predictions())
    print(f"wrote {PINNED}")


# ---------------------------------------------------------------- the paper protocols run the paper's model

PAPER_PROTOCOLS = ["7scenes-cross-scene", "ablation-office", "cross-dataset", "kitti-finetune", "rgbdv2-standard"]
CPU_PROTOCOLS = {"demo", "tum-fr1rpy"}  # sized for 2 CPU cores: the small preset from the shipped weights


def test_every_paper_protocol_resolves_matr_and_hgi2p_to_the_paper_preset():
    from i2pbench.protocol import load_protocol, shipped_protocols
    from i2pbench.runplan import resolve_methods

    assert sorted(set(shipped_protocols()) - CPU_PROTOCOLS) == PAPER_PROTOCOLS
    for name in PAPER_PROTOCOLS:
        specs = resolve_methods(["matr", "hgi2p"], load_protocol(name), {})
        assert [(s.config["preset"], s.config["fidelity"], s.config["input_color"], s.config["cloud_frame"]) for s in specs] == [("paper", "official", False, "stored")] * 2, name
        tiny = resolve_methods(["matr"], load_protocol(name), {"matr": {"preset": "tiny"}})[0].config
        assert (tiny["preset"], tiny["fidelity"], tiny["image_width"]) == ("tiny", "project", 160), name


def test_the_caption_names_rows_that_did_not_run_the_paper_preset():
    from types import SimpleNamespace

    from i2pbench.reports.captions import models_text

    config = {"resolved": {"methods": {"matr": {"config": {"preset": "tiny", "fidelity": "project"}}, "hgi2p": {"config": {"preset": "paper", "fidelity": "official"}},
                          "p2p": {"config": {}}}}}  # fmt: skip
    text = models_text(SimpleNamespace(config=config, methods=["matr", "hgi2p", "p2p"]))
    assert "matr: tiny preset, project fidelity" in text and "hgi2p" not in text and "p2p" not in text
    config["resolved"]["methods"]["matr"]["config"] = {"preset": "paper", "fidelity": "official"}
    assert models_text(SimpleNamespace(config=config, methods=["matr", "hgi2p", "p2p"])) == ""
