"""`matr` with fidelity "official" computes the official 2D3D-MATR model's function: the official
code's state dict (tests/data/matr_official, README there) loads through the documented name map
(methods/matr/official.py) and every stage reproduces the official outputs on the same inputs."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file as load_numpy
from safetensors.torch import load_file

from i2pbench.methods.matr.backbone3d import PyramidTensors
from i2pbench.methods.matr.config import MatrConfig
from i2pbench.methods.matr.data import MatrBatch, patch_validity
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
    from i2pbench.methods.matr.matching import coarse_match

    _, ours, _, batch = run
    cfg = fixture_config()
    return coarse_match(ours["img_feats_c"], ours["pcd_feats_c"], batch.node_valid, cfg.coarse_topk, cfg.coarse_threshold, cfg.coarse_min_pairs, batch.patch_valid)


def test_neighbour_limits_are_calibrated_as_the_official_code_does():
    x = load_numpy(str(FIXTURE / "inputs.safetensors"))
    clouds = [x[f"calibration_points_{j}"] for j in range(3)]
    assert calibrate_neighbor_limits(clouds, STAGES, 0.025, 2.5) == tuple(int(n) for n in x["neighbor_limits"])
