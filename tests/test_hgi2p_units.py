"""`hgi2p` building blocks against direct computations: config and training key, regions and the prior
mask, vertex features and affinities, the path maps, MP-mining (chunking, masking, axial), HE-adapting
(batched against the per-region loop), HC-pruning on a scene with a known pose, the edge loss, the
predicted edges and their precision. No data set, no training here (see test_hgi2p.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from i2pbench.config import ConfigError, from_mapping
from i2pbench.geometry import make_pose, project, transform
from i2pbench.methods.hgi2p.attention import chunked_attention
from i2pbench.methods.hgi2p.config import HgI2PConfig
from i2pbench.methods.hgi2p.edges import predicted_edges
from i2pbench.metrics import edge_precision
from i2pbench.methods.hgi2p.graph import Affinities, affinities, region_means, vertex_features
from i2pbench.methods.hgi2p.he_adapting import HEAdapting, RegionSelfAttention
from i2pbench.methods.hgi2p.losses import edge_loss
from i2pbench.methods.hgi2p.mp_mining import MPMining, normalise_rows, path_maps
from i2pbench.methods.hgi2p.pruning import consistency_scores, prune
from i2pbench.methods.hgi2p.regions import cloud_regions, edge_matrix, image_regions, prior_mask
from i2pbench.methods.matr.config import training_key, training_key_fields
from i2pbench.sample import edges_array

K = np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]])


# ---------------------------------------------------------------- config


def test_hgi2p_presets_sit_on_matr_presets_and_explicit_values_win():
    tiny, paper = HgI2PConfig(), HgI2PConfig(preset="paper")
    assert (tiny.epochs, paper.epochs) == (10, 30)  # Appendix B's 30 epochs over MATR's 20; tiny is MATR's
    assert paper.image_width == 640 and paper.max_points == 30000  # the rest from MATR's preset
    assert from_mapping(HgI2PConfig, {"preset": "paper", "epochs": 2}, "test").epochs == 2
    assert tiny.mp_paths == ("E1", "E2", "E3") and tiny.beta == 0.1 and tiny.lambda1 == 0.064 and tiny.tau_2d == 16.0
    assert tiny.delta_rej == 15.0 and tiny.tau_rej_keep == 0.85 and tiny.alpha == 1.6


def test_config_is_strict_and_checked():
    for bad, match in (({"mp_paths": ["E4"]}, "mp_paths"), ({"beta": 1.5}, "beta"), ({"tau_rej": "adaptive"}, "tau_rej"), ({"mp_dim": 30, "mp_heads": 4}, "mp_dim"), ({"image_width": 150}, "divisible"), ({"segmenter": "fastsam"}, "segmenter")):
        with pytest.raises(ConfigError, match=match):
            from_mapping(HgI2PConfig, bad, "test")


def test_training_key_ignores_exactly_the_inference_only_fields():
    base = HgI2PConfig()
    inference = {f.name for f in dataclasses.fields(HgI2PConfig) if f.metadata.get("inference_only")}
    ours = {"segmenter", "edge_threshold", "pruning", "criterion_1", "criterion_2", "delta_rej", "tau_rej", "tau_rej_keep", "tau_rej_fixed",
            "pnp_solver", "pnp_iterations", "pnp_reprojection_px", "fallback_rotation_deg", "fallback_translation_m"}  # fmt: skip
    assert ours <= inference and not inference & set(training_key_fields(base))
    noprune = dataclasses.replace(base, pruning=False, criterion_2=False, delta_rej=5.0, tau_rej="fixed", segmenter="")
    assert training_key(noprune) == training_key(base)
    for change in ({"beta": 0.2}, {"mp_paths": ("E1",)}, {"lambda1": 0.032}, {"region_feature": "centre"}, {"tau_2d": 32.0}, {"mp_attention": "full"}, {"edge_loss": "paper"}):
        assert training_key(dataclasses.replace(base, **change)) != training_key(base), change


# ---------------------------------------------------------------- regions


def test_image_regions_keep_the_largest_and_give_stored_centres():
    seg = np.zeros((12, 16), np.uint16)
    seg[:6, :8] = 3  # 48 px
    seg[6:, :] = 7  # 96 px
    seg[:6, 8:10] = 5  # 12 px
    ids, pixel_region, centres, centre_pixels = image_regions(seg, (8, 6), limit=2)
    assert ids.tolist() == [3, 7]  # label 5 is the smallest: dropped
    assert centres == pytest.approx(np.array([[3.5, 2.5], [7.5, 8.5]]))  # mean (u, v) of the stored pixels
    small = pixel_region.reshape(6, 8)
    assert (small[:3, :4] == 0).all() and (small[3:] == 1).all() and (small[:3, 4:] == -1).all()
    assert centre_pixels.tolist() == [1 * 8 + 1, 4 * 8 + 3]  # model pixels nearest each model-resolution mean


def test_cloud_regions_and_edge_matrix():
    points = np.array([[0, 0, 1], [2, 0, 1], [0, 0, 3], [5, 5, 5], [9, 9, 9]], np.float64)
    seg3d = np.array([4, 4, 9, -1, 2], np.int32)
    ids, point_region, centres, centre_points = cloud_regions(seg3d, points, limit=2)
    assert ids.tolist() == [2, 4]  # 4 has two points; 2 and 9 one each: the tie keeps the smaller id
    assert point_region.tolist() == [1, 1, -1, -1, 0] and centres[1] == pytest.approx([1, 0, 1]) and centre_points.tolist() == [4, 0]
    edges = edges_array([3, 3, 7, 5], [4, 2, 4, 4], [0.5, 0.25, 0.75, 0.9])
    assert edge_matrix(edges, np.array([3, 7]), ids).tolist() == [[0.25, 0.5], [0.0, 0.75]]  # 2D id 5 not kept


def test_prior_mask_projects_with_the_prior_and_widens_with_its_noise():
    config = HgI2PConfig()
    centres_3d = np.array([[0.0, 0.0, 2.0], [0.5, 0.0, 2.0], [0.0, 0.0, -2.0]])
    prior = make_pose(np.eye(3), np.array([-0.5, 0.0, 0.0]))  # moves the second centre onto the optical axis
    centres_2d = np.array([[80.0, 60.0], [55.0, 60.0]])
    mask, uv, in_front = prior_mask(centres_2d, centres_3d, prior, K, config)
    assert uv[:2] == pytest.approx(np.array([[55.0, 60.0], [80.0, 60.0]])) and in_front.tolist() == [True, True, False]
    assert mask.tolist() == [[False, True, False], [True, False, False]]  # with the identity it would be the diagonal
    wide = dataclasses.replace(config, prior_noise_deg=10.0, prior_noise_m=0.2)
    # tau = 16 + 100 * (0.1745 + 0.2 / 2) = 43.5 px > the 25 px between the 2D centres
    assert prior_mask(centres_2d, centres_3d, prior, K, wide)[0].tolist() == [[True, True, False], [True, True, False]]


# ---------------------------------------------------------------- graph and MP-mining


def test_vertex_features_mean_and_centre():
    torch.manual_seed(0)
    feats = F.normalize(torch.randn(10, 4), dim=1)
    region = torch.tensor([0, 0, 1, -1, 1, 1, 2, 0, -1, 2])
    means = region_means(feats, region, 3)
    for r in range(3):
        assert torch.allclose(means[r], feats[region == r].mean(0))
    assert torch.allclose(vertex_features(feats, region, None, 3, "mean"), F.normalize(means, dim=1))
    assert torch.allclose(vertex_features(feats, region, torch.tensor([7, 2, 9]), 3, "centre"), feats[[7, 2, 9]])  # re-normalised


def test_affinities_follow_exp_minus_alpha_d2_and_the_mask():
    torch.manual_seed(0)
    v2d, v3d = F.normalize(torch.randn(3, 4), dim=1), F.normalize(torch.randn(5, 4), dim=1)
    mask = (torch.rand(3, 5) > 0.5).float()
    c2d, c3d = torch.rand(3, 2) * 100, torch.rand(5, 2) * 100
    g = affinities(v2d, v3d, c2d, c3d, mask, 1.6, 0.016, positions=True)
    assert torch.allclose(g.i2p, torch.exp(-1.6 * torch.cdist(v2d, v3d) ** 2) * mask, atol=1e-6)
    assert torch.allclose(g.i2i.diagonal(), torch.ones(3)) and torch.allclose(g.p2p_pos, torch.exp(-0.016 * torch.cdist(c3d, c3d) ** 2), atol=1e-4)
    assert affinities(v2d, v3d, c2d, c3d, mask, 1.6, 0.016, positions=False).i2i_pos is None


def _graph(m: int = 4, n: int = 6, seed: int = 0) -> tuple[Affinities, torch.Tensor]:
    torch.manual_seed(seed)
    v2d, v3d = F.normalize(torch.randn(m, 8), dim=1), F.normalize(torch.randn(n, 8), dim=1)
    mask = (torch.rand(m, n) > 0.3).float()
    return affinities(v2d, v3d, torch.rand(m, 2) * 100, torch.rand(n, 2) * 100, mask, 1.6, 0.016, positions=True), mask


def test_path_maps_are_the_normalised_products():
    g, _ = _graph()
    a, b = g.i2i / g.i2i.sum(1, keepdim=True), g.p2p / g.p2p.sum(0, keepdim=True)
    maps = path_maps(g, ("E1", "E2", "E3", "E0", "E1d"))
    assert torch.allclose(maps[0], a @ g.i2p) and torch.allclose(maps[1], g.i2p @ b) and torch.allclose(maps[2], a @ g.i2p @ b)
    assert torch.equal(maps[3], g.i2p)
    assert torch.allclose(maps[4], (g.i2i_pos / g.i2i_pos.sum(1, keepdim=True)) @ g.i2p_pos)
    assert float(maps.max()) <= 1.0 + 1e-6  # weighted means of affinities


def test_mp_mining_masks_chunks_exactly_and_switches_paths():
    g, mask = _graph(5, 7)
    torch.manual_seed(1)
    full = MPMining(("E1", "E2", "E3"), 16, 4, "full", 1 << 22)
    edges = full(g, mask).detach()
    assert edges.shape == (5, 7) and torch.isfinite(edges).all() and ((edges > 0) == (mask > 0)).all() and float(edges.max()) < 1
    full.layers[0].budget = 40  # 35 tokens: one query per chunk
    assert torch.allclose(full(g, mask), edges, atol=1e-6)
    rows = normalise_rows(edges)
    assert torch.allclose(rows.sum(1)[mask.sum(1) > 0], torch.ones(int((mask.sum(1) > 0).sum())))
    axial = MPMining(("E1",), 16, 4, "axial", 1 << 22)
    assert axial.embed.in_features == 1 and len(axial.layers) == 2 and axial(g, mask).shape == (5, 7)
    # the E1-only model reads E1 alone: changing E_P2P (which only E2 and E3 use) leaves it unchanged
    other = dataclasses.replace(g, p2p=torch.eye(7))
    assert torch.equal(axial(other, mask), axial(g, mask)) and not torch.allclose(full(other, mask), edges)


def _matching_case(gen: torch.Generator, m: int = 6) -> tuple[Affinities, torch.Tensor, torch.Tensor]:
    """m 2D and m 3D regions, 3D region j a noisy copy of 2D region perm[j] (the one GT edge of that row,
    IoU 0.4); the prior mask keeps it and two non-edges in every row."""
    v2d = F.normalize(torch.randn(m, 16, generator=gen), dim=1)
    perm = torch.randperm(m, generator=gen)
    v3d = F.normalize(v2d[perm] + 0.6 * torch.randn(m, 16, generator=gen), dim=1)
    target = torch.zeros(m, m)
    target[perm, torch.arange(m)] = 0.4
    mask = (target > 0).float()
    for i in range(m):
        mask[i, [j for j in torch.randperm(m, generator=gen).tolist() if target[i, j] == 0][:2]] = 1
    return affinities(v2d, v3d, None, None, mask, 1.6, 0.016, positions=False), mask, target


def _trained_ranking(loss: str) -> tuple[float, float]:
    """MP-mining (axial) trained on the edge loss `loss` for 100 random matching cases; on 20 new ones:
    (the share of rows whose highest masked E^ is the GT edge, the precision of E^ >= edge_threshold)."""
    torch.manual_seed(0)
    mining = MPMining(("E1", "E2", "E3"), 16, 4, "axial", 1 << 22)
    optimiser = torch.optim.Adam(mining.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    for _ in range(100):
        g, mask, target = _matching_case(gen)
        optimiser.zero_grad()
        edge_loss(mining(g, mask), target, mask, loss).backward()
        optimiser.step()
    gen, top, precision = torch.Generator().manual_seed(99), [], []
    threshold = HgI2PConfig().edge_threshold
    with torch.no_grad():
        for _ in range(20):
            g, mask, target = _matching_case(gen)
            edges = mining(g, mask)
            top.append(float((edges.masked_fill(mask == 0, -1).argmax(1) == target.argmax(1)).float().mean()))
            predicted = edges >= threshold
            precision.append(float((predicted & (target > 0)).sum() / predicted.sum().clamp(min=1)))
    return float(np.mean(top)), float(np.mean(precision))


def test_trained_mp_mining_ranks_the_pairs_of_a_row_apart(one_torch_thread):
    """One GT edge and two masked non-edges per row (base rate 1/3): with the masked edge loss the
    trained MP-mining puts the edge first in most rows and its predicted edges beat the base rate; the
    paper's positives-only loss never asks a non-edge to be low, so every masked pair stays an edge."""
    top, precision = _trained_ranking("masked")
    assert top > 0.7 and precision > 1 / 3 + 0.2
    top_paper, precision_paper = _trained_ranking("paper")
    assert precision_paper == pytest.approx(1 / 3) and top_paper < top


def test_chunked_attention_equals_one_call():
    torch.manual_seed(0)
    q, k, v = torch.randn(2, 3, 50, 8), torch.randn(2, 3, 40, 8), torch.randn(2, 3, 40, 8)
    keys = torch.rand(2, 3, 40) > 0.2
    one = F.scaled_dot_product_attention(q, k, v, attn_mask=keys[..., None, :])
    assert torch.allclose(chunked_attention(q, k, v, budget=6 * 40 * 7, key_mask=keys), one, atol=1e-6)
    assert torch.allclose(chunked_attention(q, k, v, budget=1), F.scaled_dot_product_attention(q, k, v), atol=1e-6)


# ---------------------------------------------------------------- HE-adapting


def test_batched_region_attention_equals_the_per_region_loop():
    torch.manual_seed(0)
    layer = RegionSelfAttention(8, beta=0.1, budget=1 << 22)
    feats = torch.randn(40, 8)
    region = torch.tensor([2, 0, -1, 1] * 10)
    region[:7] = 0  # uneven sizes: 12, 8, 10 tokens and 10 outside every region
    messages = torch.randn(3, 8)
    batched, looped = layer(feats, region, messages), layer.loop(feats, region, messages)
    assert torch.allclose(batched, looped, atol=1e-6)
    assert torch.equal(batched[region == -1], feats[region == -1])  # outside every region: unchanged
    assert not torch.allclose(batched[region >= 0], feats[region >= 0])
    layer.budget = 5  # chunked queries, same answer
    assert torch.allclose(layer(feats, region, messages), looped, atol=1e-6)


def test_eq6_messages_come_from_each_regions_own_links():
    torch.manual_seed(0)
    edges = normalise_rows(torch.tensor([[0.6, 0.4, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.6, 0.4, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]))
    v2d, v3d = F.normalize(torch.randn(4, 8), dim=1), F.normalize(torch.randn(4, 8), dim=1)
    he = HEAdapting(8, beta=0.1, budget=1 << 22)
    m2d, m3d = he.messages(v2d, v3d, edges)
    assert m2d.shape == (4, 8) and m3d.shape == (4, 8)
    assert not torch.allclose(m2d[0], m2d[1], atol=1e-3)  # different links, different messages
    assert torch.equal(m2d[3], torch.zeros(8)) and torch.equal(m3d[3], torch.zeros(8))  # no link: no message
    # region 1's only link is 3D region 2: its message is that region's value, whatever its query
    assert torch.allclose(m2d[1], he.w_points(v3d[2]), atol=1e-6)
    # a flat attention (zero queries) gives the E^-weighted mean of the linked values, W g^P_i (Eq. 6)
    with torch.no_grad():
        he.w_image.weight.zero_()
    flat, _ = he.messages(v2d, v3d, edges)
    assert torch.allclose(flat[0], he.w_points(0.6 * v3d[0] + 0.4 * v3d[1]), atol=1e-6)
    assert torch.allclose(flat[0], flat[2]) and not torch.allclose(flat[0], flat[1], atol=1e-3)  # same links, same message
    # a message moves only with its own links: changing region 1's row leaves region 0's message as it was
    other = edges.clone()
    other[1] = torch.tensor([0.0, 0.5, 0.0, 0.5])
    moved, _ = he.messages(v2d, v3d, other)
    assert torch.allclose(moved[0], flat[0]) and not torch.allclose(moved[1], flat[1], atol=1e-3)


def test_beta_zero_keeps_the_features():
    torch.manual_seed(0)
    edges = normalise_rows(torch.rand(3, 4) * (torch.rand(3, 4) > 0.3))
    v2d, v3d = torch.randn(3, 8), torch.randn(4, 8)
    pixels, region = torch.randn(20, 8), torch.arange(20) % 3
    zero = HEAdapting(8, beta=0.0, budget=1 << 22)
    out0, _ = zero(pixels, region, torch.randn(9, 8), torch.arange(9) % 4, v2d, v3d, edges)
    assert torch.equal(out0, pixels)  # beta = 0: the features stay the features


# ---------------------------------------------------------------- HC-pruning


def _scene(n_in: int = 60, n_out: int = 40, seed: int = 0):
    """A camera at T, 4 x 4 regions on a plane 3 m away: region (r) in 2D = region (r) in 3D; inliers are
    exact projections, outliers are pixels moved by 40-80 px into another region."""
    rng = np.random.default_rng(seed)
    T = make_pose(np.eye(3), np.array([0.1, -0.05, 0.0]))
    points = np.column_stack([rng.uniform(-2.4, 2.4, n_in + n_out), rng.uniform(-1.8, 1.8, n_in + n_out), np.full(n_in + n_out, 3.0)])
    uv, _ = project(transform(T, points), K)
    pixels = uv.copy()
    pixels[n_in:] += rng.choice([-1, 1], (n_out, 2)) * rng.uniform(40, 80, (n_out, 2))

    def cell(u, v):
        return (np.clip(v // 30, 0, 3) * 4 + np.clip(u // 40, 0, 3)).astype(np.int64)

    grid = np.stack(np.meshgrid(np.arange(4) * 40 + 20.0, np.arange(4) * 30 + 15.0), -1).reshape(-1, 2)
    centres_3d = transform(np.linalg.inv(T), np.column_stack([(grid - K[:2, 2]) * 3.0 / 100.0, np.full(16, 3.0)]))
    edges = np.eye(16)
    return pixels, points, cell(pixels[:, 0], pixels[:, 1]), cell(uv[:, 0], uv[:, 1]), edges, grid, centres_3d, T


def test_hc_pruning_keeps_the_inliers_by_either_criterion():
    pixels, points, px_region, pt_region, edges, c2d, c3d, T = _scene()
    prior = make_pose(np.eye(3), np.array([0.15, -0.05, 0.05])) @ T  # 15 cm off
    config = HgI2PConfig()
    out = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, prior, config, seed=0)
    assert not out.fallback and np.abs(out.pose - T).max() < 1e-3  # the region pose recovers T from the centres
    usac = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, prior, dataclasses.replace(config, pnp_solver="usac"), seed=0)
    assert np.abs(usac.pose - T).max() < 1e-3 and (usac.keep == out.keep).all()
    inlier = np.arange(100) < 60
    assert out.criterion_1[inlier].all() and not out.criterion_1[~inlier].any()
    assert out.criterion_2.sum() == math.ceil(0.85 * 100)  # top-k keeps 85 %
    assert (out.keep == (out.criterion_1 | out.criterion_2)).all()
    only_1 = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, prior, dataclasses.replace(config, criterion_2=False), 0)
    assert (only_1.keep == inlier).all()
    none = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, prior, dataclasses.replace(config, criterion_1=False, criterion_2=False), 0)
    assert none.keep.all()
    fixed = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, prior, dataclasses.replace(config, tau_rej="fixed", tau_rej_fixed=0.9999), 0)
    assert fixed.criterion_2[inlier].all() and fixed.criterion_2.sum() < 100  # exact inliers score cos = 1


def test_hc_pruning_thresholds_and_the_fallback():
    pixels, points, px_region, pt_region, edges, c2d, c3d, T = _scene()
    config = dataclasses.replace(HgI2PConfig(), criterion_2=False)
    shifted = pixels + np.array([12.0, 0.0])  # every pixel 12 px off the projection, still in its region
    tight = prune(shifted, points, px_region, pt_region, edges, c2d, c3d, K, T, dataclasses.replace(config, delta_rej=10.0), 0)
    loose = prune(shifted, points, px_region, pt_region, edges, c2d, c3d, K, T, dataclasses.replace(config, delta_rej=15.0), 0)
    assert tight.keep.sum() < loose.keep.sum()
    far = make_pose(np.eye(3), np.array([0.0, 0.0, 1.0])) @ T
    strict = dataclasses.replace(config, fallback_translation_m=0.05)
    out = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, far, strict, 0)
    assert out.fallback and np.array_equal(out.pose, far)  # the region pose is 1 m from this prior: the prior is kept


def test_criterion_one_without_a_region_pose_keeps_the_linked_pairs():
    pixels, points, px_region, pt_region, edges, c2d, c3d, T = _scene()
    config = dataclasses.replace(HgI2PConfig(), criterion_2=False, fallback_translation_m=0.05)
    far = make_pose(np.eye(3), np.array([0.0, 0.0, 1.0])) @ T  # T~ is 1 m from this prior: no region pose
    out = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, far, config, 0)
    linked = px_region == pt_region  # the scene's edges link region r to region r
    assert out.fallback and (out.keep == linked).all() and (~linked).any()  # no reprojection test against the prior
    with_pose = prune(pixels, points, px_region, pt_region, edges, c2d, c3d, K, T, config, 0)
    assert not with_pose.fallback and with_pose.keep.sum() < out.keep.sum()  # with T~ the reprojection test applies
    no_links = prune(pixels, points, px_region, pt_region, edges * 0.01, c2d, c3d, K, far, config, 0)
    assert no_links.fallback and not no_links.criterion_1.any() and no_links.keep.all()  # E^ under edge_threshold: criterion I takes no part


def test_consistency_score_is_the_cosine_of_the_offset_vectors():
    pixels = np.array([[10.0, 20.0]])
    projected = np.array([[12.0, 18.0]])
    c2d = np.array([[0.0, 0.0], [50.0, 10.0]])
    c3d_uv = np.array([[1.0, 1.0], [49.0, 12.0], [0.0, 0.0]])
    edges = np.array([[0.7, 0.3, 0.0], [0.0, 1.0, 0.0]])
    q = edges @ c3d_uv
    s, t = (pixels - c2d).reshape(-1), (projected - q).reshape(-1)
    score = consistency_scores(pixels, projected, edges, c2d, c3d_uv, np.array([True, True, True]))
    assert score[0] == pytest.approx(s @ t / np.linalg.norm(s) / np.linalg.norm(t))


# ---------------------------------------------------------------- loss and edges


def test_edge_loss_on_the_gt_edges_or_the_whole_prior_mask():
    predicted = torch.tensor([[0.5, 0.2], [0.0, 0.9]])
    target = torch.tensor([[0.4, 0.0], [0.3, 0.6]])
    prior = torch.tensor([[1.0, 1.0], [0.0, 1.0]])
    assert float(edge_loss(predicted, target, prior, "paper")) == pytest.approx(0.1**2 + 0.3**2)  # (1, 0) lies outside the prior
    assert float(edge_loss(predicted, target, prior, "masked")) == pytest.approx(0.1**2 + 0.2**2 + 0.3**2)  # the masked non-edge too


def test_predicted_edges_and_their_precision():
    edges = np.array([[0.6, 0.35, 0.05], [0.0, 0.0, 1.0]])
    found = predicted_edges(edges, np.array([3, 8]), np.array([10, 11, 12]), 0.1)
    assert [(int(i), int(j)) for i, j in zip(found["i"], found["j"])] == [(3, 10), (3, 11), (8, 12)] and found["iou"] == pytest.approx([0.6, 0.35, 1.0])
    truth = edges_array([3, 8, 8], [10, 11, 12], [0.4, 0.2, 0.0])  # (8, 12) has IoU 0: not an edge
    assert edge_precision(found, truth) == pytest.approx(1 / 3)
    assert math.isnan(edge_precision(found[:0], truth))
