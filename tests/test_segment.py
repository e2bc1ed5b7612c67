"""2D segmenters, SAM3D-style 3D fusion and GT heterogeneous edges, on scenes rendered in memory with
the synth renderer (indoor room with a hand-held camera; a street scanned by a spinning LiDAR)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from i2pbench.convert.hooks import ContributingFrame
from i2pbench.geometry import backproject, invert, make_pose, transform
from i2pbench.imageio import encode_png
from i2pbench.reader import read_samples
from i2pbench.sample import Sample
from i2pbench.errors import ConfigError, PluginError
from i2pbench.segment import FusionConfig, annotator_factory, make_annotator, make_segmenter, project_segments
from i2pbench.segment.base import merge_small_regions
from i2pbench.segment.stats import segment_stats
from i2pbench.store import DatasetWriter, read_manifest, sha256_file
from i2pbench.synth.config import SynthConfig
from i2pbench.synth.oracle import MANIFEST, write_image_ids
from i2pbench.synth.render import PinholeCamera, render_view, scan_lidar
from i2pbench.synth.scene import build_room, build_street
from i2pbench.synth.trajectories import DrivingPath, HandheldPath
from i2pbench.toy import toy_sample

CAMERA = PinholeCamera(525.0, 525.0, 319.5, 239.5, 640, 480)
VOXEL = 0.015


def voxel_first(points: np.ndarray, ids: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """One point (the first) per voxel, with its id."""
    _, first = np.unique(np.floor(points / voxel).astype(np.int64), axis=0, return_index=True)
    return points[first].astype(np.float32), ids[first]


class Room:
    """Eight hand-held frames of a synthetic room written as raw files with the synth oracle, a cloud
    fused from them in frame 0's camera (with the object id of every point) and samples on it."""

    def __init__(self, rawdir, n_frames: int = 8, step: float = 6.0, seed: int = 3):
        config = SynthConfig()
        rng = np.random.default_rng(seed)
        scene, centre = build_room(rng, config)
        path = HandheldPath(centre, config, rng)
        (rawdir / MANIFEST).write_text(json.dumps({"generator": "test"}))
        poses = [path.pose(k * step) for k in range(n_frames)]
        self.frames, self.ids, clouds, cloud_ids = [], [], [], []
        for k, T_world_cam in enumerate(poses):
            view = render_view(scene, CAMERA, T_world_cam, config.shading_ambient)
            rel = f"seq-01/frame-{k:06d}.color.png"
            (rawdir / "seq-01").mkdir(exist_ok=True)
            (rawdir / rel).write_bytes(encode_png(view.rgb))
            write_image_ids(rawdir, rel, view.ids)
            T_cloud_cam = invert(poses[0]) @ T_world_cam
            self.frames.append(ContributingFrame(k, view.rgb, view.depth, CAMERA.K, T_cloud_cam, {"image": str(rawdir / rel)}))
            self.ids.append(view.ids)
            cam, uv = backproject(view.depth[::2, ::2], np.diag([0.5, 0.5, 1.0]) @ CAMERA.K)
            clouds.append(transform(T_cloud_cam, cam.astype(np.float64)))
            cloud_ids.append(view.ids[::2, ::2][uv[:, 1].astype(int), uv[:, 0].astype(int)])
        self.points, self.point_ids = voxel_first(np.concatenate(clouds), np.concatenate(cloud_ids), VOXEL)

    def sample(self, k: int) -> Sample:
        frame = self.frames[k]
        return Sample(
            dataset="synth", scene="room", sequence="seq-01", frame=k, split="test",
            image=frame.image, intrinsics=CAMERA.K, points=self.points,
            colors=np.zeros((len(self.points), 3), np.uint8), T_cam_from_cloud=invert(frame.T_cloud_cam),
            depth=np.round(frame.depth_m * 1000).astype(np.uint16), depth_scale=1000.0,
        )


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Room:
    return Room(tmp_path_factory.mktemp("room"))


def majority(labels: np.ndarray, truth: np.ndarray) -> dict[int, tuple[int, float]]:
    """For each label > -1 / > 0: (most common truth id, its share)."""
    out = {}
    for label in np.unique(labels):
        if label <= 0 and labels.dtype != np.int32 or label < 0:
            continue
        values, counts = np.unique(truth[labels == label], return_counts=True)
        out[int(label)] = (int(values[counts.argmax()]), counts.max() / counts.sum())
    return out


def test_oracle_edges_link_every_visible_object_and_no_hidden_one(room):
    k = 4
    sample = make_annotator("oracle")(room.sample(k), room.frames)
    image_ids = room.ids[k]
    seg2d_obj = {obj: label for label, (obj, share) in majority(sample.seg2d, image_ids).items() if share > 0.99}
    seg3d_obj = {}
    for label, (obj, share) in majority(sample.seg3d, room.point_ids).items():
        assert share > 0.97, f"3D segment {label} mixes objects ({share:.3f} of object {obj})"
        seg3d_obj[obj] = label
    pixels = np.bincount(image_ids.ravel(), minlength=64)
    visible = [obj for obj in np.nonzero(pixels >= 2000)[0] if obj > 0]
    hidden = [obj for obj in seg3d_obj if pixels[obj] == 0]
    assert len(visible) >= 3 and hidden, "the scene must show several objects and keep some out of view"
    iou = {(int(e["i"]), int(e["j"])): float(e["iou"]) for e in sample.edges}
    for obj in visible:
        assert obj in seg2d_obj and obj in seg3d_obj, f"object {obj} lacks a 2D or 3D segment"
        assert iou.get((seg2d_obj[obj], seg3d_obj[obj]), 0.0) >= 0.6, f"object {obj}: IoU {iou.get((seg2d_obj[obj], seg3d_obj[obj]))}"
    linked = set(sample.edges["j"].tolist())
    for obj in hidden:
        assert seg3d_obj[obj] not in linked, f"object {obj} is not in the image but its 3D segment has an edge"


def test_fusion_merges_an_object_seen_in_several_frames_into_one_segment(room):
    sample = make_annotator("oracle")(room.sample(0), room.frames)
    seen_in = {obj: sum(int((ids == obj).sum() > 2000) for ids in room.ids) for obj in np.unique(room.point_ids)}
    objects = [obj for obj, n in seen_in.items() if n >= 3 and obj > 0]
    assert objects, "some object must be seen in at least 3 frames"
    for obj in objects:
        labels = sample.seg3d[room.point_ids == obj]
        values, counts = np.unique(labels, return_counts=True)
        assert values[counts.argmax()] >= 0 and counts.max() / len(labels) > 0.95, f"object {obj} split over {dict(zip(values, counts))}"
    sizes = np.bincount(room.point_ids)
    min_points = FusionConfig().min_points
    big, any_size = np.count_nonzero(sizes[1:] >= 2 * min_points), np.count_nonzero(sizes[1:] >= min_points)
    assert big <= sample.seg3d.max() + 1 <= any_size  # one 3D segment per object (tiny ones may drop out)
    # Without merging every frame's labels stay apart: far more segments than objects.
    separate = make_annotator("oracle", {"fusion": {"merge_ratio": 1.0, "min_shared": 10**9}})(room.sample(0), room.frames)
    assert separate.seg3d.max() + 1 > 2 * any_size


def test_felzenszwalb_counts_in_range_and_edges_collapse_under_a_wrong_pose(room):
    options = {"min_regions": 10, "max_regions": 60}
    segmenter = make_segmenter("felzenszwalb", options)
    for frame in room.frames:
        n = int(segmenter.segment(frame.image).max())
        assert 10 <= n <= 60, n
    annotator = make_annotator("felzenszwalb", {"segmenter": options})
    good = annotator(room.sample(4), room.frames)
    shift = make_pose(np.eye(3), [0.2, 0.0, 0.0])
    wrong = replace(good, T_cam_from_cloud=shift @ good.T_cam_from_cloud)
    from i2pbench.segment import compute_edges

    wrong.edges = compute_edges(wrong.seg2d, wrong.points, wrong.seg3d, wrong.T_cam_from_cloud, wrong.intrinsics, None)
    right, shifted = segment_stats(good)["mean_best_iou"], segment_stats(wrong)["mean_best_iou"]
    assert right > 0.55 and shifted < right - 0.2, (right, shifted)


def lidar_street(seed: int = 1, scans: int = 5):
    """A street scanned by the LiDAR at 5 consecutive poses, fused into the middle camera's frame, and
    that camera's object ids."""
    config = SynthConfig()
    rng = np.random.default_rng(seed)
    scene = build_street(rng, config, 40.0)
    path = DrivingPath(config, rng)
    cam_from_vehicle = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
    middle = path.pose(scans // 2)
    camera = PinholeCamera(360.0, 360.0, 319.5, 239.5, 640, 480)
    view = render_view(scene, camera, middle @ invert(cam_from_vehicle), config.shading_ambient)
    points, ids = [], []
    for s in range(scans):
        scan = scan_lidar(scene, path.pose(s), 900, config.lidar_min_range_m, 60.0)
        points.append(transform(cam_from_vehicle @ invert(middle) @ path.pose(s), scan.points.astype(np.float64)))
        ids.append(scan.ids)
    points, ids = voxel_first(np.concatenate(points), np.concatenate(ids), 0.05)
    return points, ids, view, camera


def test_sparse_lidar_cloud_gives_filled_projected_masks():
    points, ids, view, camera = lidar_street()
    seg3d = ids.astype(np.int32) - 1  # object ids as 3D segments
    filled = project_segments(points, seg3d, np.eye(4), camera.K, 640, 480)
    bare = project_segments(points, seg3d, np.eye(4), camera.K, 640, 480, config=replace_edges(splat_radius=0, fill_radius=0))
    rays = camera.rays.reshape(480, 640, 3)  # camera x right, y down, z forward; the LiDAR sits at the camera
    elevation = np.degrees(np.arctan2(-rays[..., 1], np.hypot(rays[..., 0], rays[..., 2])))
    near = (view.depth > 0) & (view.depth < 25) & (elevation > -24.0) & (elevation < 1.5)  # what the beams cover
    coverage, bare_coverage = (filled[near] >= 0).mean(), (bare[near] >= 0).mean()
    assert coverage > 0.9 and bare_coverage < 0.5, (coverage, bare_coverage)
    agree = (filled[near] + 1 == view.ids[near].astype(np.int32)).mean()
    assert agree > 0.85, agree


def replace_edges(**changes):
    from i2pbench.segment import EdgeConfig

    return EdgeConfig(**changes)


def test_merge_small_regions_joins_the_longest_border_and_caps_the_count():
    labels = np.ones((40, 40), np.int64)
    labels[:, 20:] = 2
    labels[10:13, 18:21] = 3  # 9 px, borders 1 on 6 px and 2 on 4 px... mostly region 1
    labels[30:33, 22:26] = 4  # 12 px inside region 2
    out = merge_small_regions(labels, min_area=20, max_regions=10)
    assert out.max() == 2 and (out[30:33, 22:26] == out[0, 39]).all() and (out[10:13, 18:20] == out[0, 0]).all()
    stripes = np.repeat(np.arange(1, 11), 4)[None, :].repeat(8, axis=0)
    assert merge_small_regions(stripes, min_area=1, max_regions=4).max() == 4


def test_registry_rejects_unknown_names_and_keys_and_sam_needs_its_package(tmp_path):
    with pytest.raises(PluginError, match="unknown segmenter 'fast'"):
        make_segmenter("fast")
    with pytest.raises(ValueError, match="scales"):
        make_segmenter("felzenszwalb", {"scales": 3})
    with pytest.raises(ValueError, match="fusoin"):
        make_annotator("slic", {"fusoin": {}})
    with pytest.raises(ValueError, match="merge_ratio"):
        FusionConfig(merge_ratio=0)
    with pytest.raises(ConfigError, match="mobile_sam"):
        make_segmenter("mobile_sam", {"checkpoint": str(tmp_path / "mobile_sam.pt")})


def test_sam_adapter_with_a_randomly_initialised_model():
    """A tiny randomly initialised SAM (256 px input, one encoder block) through the adapter."""
    try:
        from segment_anything.modeling import ImageEncoderViT, MaskDecoder, PromptEncoder, Sam, TwoWayTransformer
    except ImportError as exc:
        pytest.skip(f"segment_anything does not import here ({exc}); it installs from PyPI but imports torchvision, which does not install beside this torch")
    import torch

    from i2pbench.segment.segmenters.sam import SamConfig, SamSegmenter

    with pytest.raises(FileNotFoundError, match="missing.pth"):
        SamSegmenter(SamConfig(checkpoint="missing.pth"))
    torch.manual_seed(0)
    model = Sam(
        image_encoder=ImageEncoderViT(img_size=256, patch_size=16, embed_dim=32, depth=1, num_heads=2, out_chans=256),
        prompt_encoder=PromptEncoder(embed_dim=256, image_embedding_size=(16, 16), input_image_size=(256, 256), mask_in_chans=16),
        mask_decoder=MaskDecoder(num_multimask_outputs=3, transformer=TwoWayTransformer(depth=1, embedding_dim=256, mlp_dim=256, num_heads=8), transformer_dim=256),
    )
    config = SamConfig(points_per_side=4, pred_iou_thresh=-10.0, stability_score_thresh=-10.0, min_area=1)
    labels = SamSegmenter(config, model=model).segment(toy_sample(0, width=128, height=96).image)
    assert labels.shape == (96, 128) and labels.dtype == np.uint16 and labels.max() >= 1


def test_masks_segmenter_reads_label_pngs_next_to_the_frames(tmp_path):
    image = np.zeros((48, 64, 3), np.uint8)
    labels = np.zeros((24, 32), np.uint16)
    labels[:, 16:] = 7
    (tmp_path / "masks").mkdir()
    (tmp_path / "masks" / "frame-000000.color.png").write_bytes(encode_png(labels))
    segmenter = make_segmenter("masks")
    out = segmenter.segment(image, {"image": str(tmp_path / "frame-000000.color.png")})
    assert out.shape == (48, 64) and set(np.unique(out)) == {0, 1} and (out[:, 32:] == 1).all()
    with pytest.raises(FileNotFoundError, match="frame-000001.color.png"):
        segmenter.segment(image, {"image": str(tmp_path / "frame-000001.color.png")})
    with pytest.raises(ValueError, match="no 'image' file"):
        segmenter.segment(image, {})


def test_segment_command_rewrites_parts_in_place_with_fresh_hashes(tmp_path):
    from i2pbench.commands.segment import main

    writer = DatasetWriter(tmp_path, "toy", "test", "1", {"voxel": 0.015})
    with writer.scene("room") as scene:
        for k in range(3):
            scene.add(toy_sample(k, frame=k))
    before = read_manifest(tmp_path / "toy")
    main(tmp_path, segmenter="slic", dataset=None, raw=None, options=None, own_frame=False, executor="local", workers=1, address=None)
    after = read_manifest(tmp_path / "toy")
    part = "room/part-00000.parquet"
    assert after["scenes"]["room"]["files"][part] == sha256_file(tmp_path / "toy" / part) != before["scenes"]["room"]["files"][part]
    assert after["scenes"]["room"]["segmentation"]["segmenter"] == "slic"
    samples = read_samples(tmp_path)
    assert len(samples) == 3 and not list((tmp_path / "toy" / "room").glob(".*"))
    # The clouds with their new seg3d went to a new cloud table; the old one, now unused, is gone.
    files = sorted(p.name for p in (tmp_path / "toy" / "room").iterdir())
    assert files == ["clouds-00001.parquet", "part-00000.parquet"] and sorted(after["scenes"]["room"]["files"]) == [f"room/{f}" for f in files]
    from i2pbench.validate import validate_data

    assert validate_data(tmp_path).ok
    for sample, k in zip(samples, range(3)):
        original = toy_sample(k, frame=k)
        assert np.array_equal(sample.points, original.points) and np.array_equal(sample.image, original.image)
        stats = segment_stats(sample)
        assert stats["segments2d"] >= 8 and stats["mean_best_iou"] > 0.5 and sample.seg3d.dtype == np.int32


def test_prepare_hook_and_segment_command_agree_on_synth_7scenes(tmp_path):
    """`prepare --segmenter oracle` fills the graph through the pipeline's hook; `segment --raw` reloads
    the same contributing frames from `source` and reproduces it; without --raw it says it fell back."""
    from i2pbench.convert import CONVERTERS
    from i2pbench.convert.config import PrepareConfig
    from i2pbench.convert.pipeline import prepare
    from i2pbench.segment.rewrite import segment_dataset
    from i2pbench.synth import synthesize

    synthesize(tmp_path / "raw", "7scenes", scenes=1, frames=6, seed=0)
    config = PrepareConfig(fragment_frames=6, stride=3, segmenter="oracle")
    prepare(CONVERTERS.get("7scenes")(tmp_path / "raw"), tmp_path / "data", config, None, progress=False, annotator=annotator_factory("oracle"))
    prepared = {s.sample_id: s for s in read_samples(tmp_path / "data")}
    assert prepared and all(segment_stats(s)["mean_best_iou"] > 0.6 for s in prepared.values())
    report = segment_dataset(tmp_path / "data", "oracle", raw_root=tmp_path / "raw")
    assert report.from_raw == len(prepared) and not report.own_view
    for sample in read_samples(tmp_path / "data"):
        before = prepared[sample.sample_id]
        assert np.array_equal(sample.seg3d, before.seg3d) and np.array_equal(sample.edges, before.edges)
    report = segment_dataset(tmp_path / "data", "slic")
    assert report.from_raw == 0 and sum(report.own_view.values()) == len(prepared) and "own image+depth" in report.summary()


def kitti_point_ids(raw, sample: Sample, voxel: float) -> np.ndarray:
    """The synth object id of each stored KITTI point: that of the nearest raw point of its fused scans,
    or -1 where the raw points within one voxel carry several ids (a voxel mixing objects has no single
    true id)."""
    from scipy.spatial import cKDTree

    from i2pbench.datasets.kitti import raw as kraw
    from i2pbench.synth import read_oracle

    seq = kraw.KittiSequence.open(raw, sample.scene, "left")
    scans, ids = [], []
    for j in sample.source["fused_scans"]:
        T = invert(seq.poses[sample.frame]) @ seq.poses[j] @ seq.calib.Tr
        scans.append(transform(T, kraw.read_scan(seq.scan_path(j)).astype(np.float64)))
        ids.append(read_oracle(seq.scan_path(j)).astype(np.int64))
    tree, ids = cKDTree(np.concatenate(scans)), np.concatenate(ids)
    T_cloud_world = np.array(sample.source["cloud_frame"]["T_cloud_from_world"]).reshape(4, 4)
    points = transform(invert(seq.poses[sample.frame]) @ invert(T_cloud_world), sample.points.astype(np.float64))
    truth = ids[tree.query(points)[1]]
    mixed = np.array([np.ptp(ids[near]) > 0 for near in tree.query_ball_point(points, voxel)])
    return np.where(mixed, -1, truth)


def segment_purity(seg3d: np.ndarray, truth: np.ndarray) -> list[float]:
    """Per 3D segment, the share of its points (those with a true id) carrying its majority id."""
    shares = []
    for label in np.unique(seg3d[(seg3d >= 0) & (truth >= 0)]):
        _, counts = np.unique(truth[(seg3d == label) & (truth >= 0)], return_counts=True)
        shares.append(counts.max() / counts.sum())
    return shares


def test_prepare_hook_and_segment_command_agree_on_synth_kitti(tmp_path):
    """`prepare kitti --segmenter oracle` fuses one frame per LiDAR scan (its image, pose and scan) and
    `segment --raw` reloads the same frames from `source` and reproduces it. The multi-scan 3D segments
    are at least as pure (share of the majority oracle id per segment) as those fused from the sample's
    own image alone (the former fallback), overall and on the points both label, and cover far more."""
    from i2pbench.convert import CONVERTERS
    from i2pbench.convert.config import PrepareConfig
    from i2pbench.convert.pipeline import prepare
    from i2pbench.segment.annotate import own_view
    from i2pbench.segment.rewrite import segment_dataset
    from i2pbench.synth import synthesize

    raw, data, voxel, options = tmp_path / "raw", tmp_path / "data", 0.1, {"fuse_scans": 5}
    synthesize(raw, "kitti", scenes=1, frames=11, seed=5)
    config = PrepareConfig(voxel=voxel, min_overlap=0.1, stride=5, segmenter="oracle")
    prepare(CONVERTERS.get("kitti")(raw, options), data, config, None, progress=False, annotator=annotator_factory("oracle"))
    prepared = {s.sample_id: s for s in read_samples(data)}
    assert sorted(s.frame for s in prepared.values()) == [0, 5, 10]
    report = segment_dataset(data, "oracle", raw_root=raw)
    assert report.from_raw == len(prepared) and not report.own_view
    for sample in read_samples(data):
        before = prepared[sample.sample_id]
        assert np.array_equal(sample.seg2d, before.seg2d) and np.array_equal(sample.seg3d, before.seg3d)
        assert np.array_equal(sample.edges, before.edges)

    converter = CONVERTERS.get("kitti")(raw, options)
    multi, single, multi_both, single_both, coverage = [], [], [], [], []
    for sample in prepared.values():
        frames = converter.contributing_frames(sample, config)
        assert [f.frame for f in frames] == sample.source["fused_scans"] and len(frames) >= 6
        assert all(f.depth_m is None and len(f.sensor_points) > 1000 and Path(f.files["image"]).is_absolute() for f in frames)
        truth = kitti_point_ids(raw, sample, voxel)
        alone = make_annotator("oracle").cloud_segments(sample, [own_view(sample, raw)])
        both = (alone >= 0) & (sample.seg3d >= 0)
        multi += segment_purity(sample.seg3d, truth)
        single += segment_purity(alone, truth)
        multi_both += segment_purity(np.where(both, sample.seg3d, -1), truth)
        single_both += segment_purity(np.where(both, alone, -1), truth)
        coverage.append(((sample.seg3d >= 0).mean(), (alone >= 0).mean()))
    # measured: purity 0.986 vs 0.984, on common points 0.996 vs 0.984, coverage 0.95 vs 0.62
    assert np.mean(multi) >= np.mean(single) and np.mean(multi_both) >= np.mean(single_both), (np.mean(multi), np.mean(single), np.mean(multi_both), np.mean(single_both))
    (multi_cover, single_cover) = np.mean(coverage, axis=0)
    assert multi_cover > single_cover + 0.2, (multi_cover, single_cover)


def test_the_images_own_labels_do_not_vote_into_its_3d_segments(tmp_path):
    """By default a fragment's seg3d comes from frames that are not its image samples: at stride 2 from
    the frames between them (one seg3d, the cloud stored once), at stride 1 from the other half of the
    fragment (two seg3d, two cloud rows); `seg3d_own_frame` restores the old voting, recorded in the
    parameters; `segment --raw` makes the same choices; a single-frame cloud honestly says `own-only`."""
    from i2pbench.convert import CONVERTERS
    from i2pbench.convert.config import PrepareConfig
    from i2pbench.convert.pipeline import prepare
    from i2pbench.segment.rawframes import RawFrames
    from i2pbench.segment.rewrite import segment_dataset
    from i2pbench.synth import synthesize

    synthesize(tmp_path / "raw", "7scenes", scenes=1, frames=4, seed=0)
    converter = CONVERTERS.get("7scenes")(tmp_path / "raw")
    runs = {}
    for name, options in {"stride1": {}, "stride2": {"stride": 2}, "own": {"seg3d_own_frame": True}, "single": {"pairing": "single"}}.items():
        config = PrepareConfig(fragment_frames=4, segmenter="slic", **options)
        prepare(converter, tmp_path / name, config, progress=False, annotator=annotator_factory("slic"))
        runs[name] = {s.sample_id: s for s in read_samples(tmp_path / name)}
        entries = read_manifest(tmp_path / name / "7scenes")["scenes"]["room01"]
        runs[name + ":clouds"] = entries["n_clouds"]
        assert entries["parameters"]["seg3d_own_frame"] is (name == "own")
    for s in runs["stride1"].values():
        segments = s.source["segments"]
        assert segments["seg3d_voting"] == "other-half" and s.frame not in segments["seg3d_frames"] and len(segments["seg3d_frames"]) == 2
    for s in runs["stride2"].values():
        assert s.source["segments"] == {"seg3d_voting": "unpaired", "seg3d_frames": [1, 3]}
    for s in runs["own"].values():
        assert s.source["segments"] == {"seg3d_voting": "all", "seg3d_frames": [0, 1, 2, 3]}
    for s in runs["single"].values():
        assert s.source["segments"] == {"seg3d_voting": "own-only", "seg3d_frames": [s.frame]}
    sequences = len({s.sequence for s in runs["own"].values()})
    assert (runs["stride1:clouds"], runs["stride2:clouds"], runs["own:clouds"]) == (2 * sequences, sequences, sequences)
    # The labels really are the voters' only: fusing them alone gives the stored seg3d, and the image's
    # own labels, when they vote, change it.
    sample = runs["stride1"]["7scenes/room01/seq-01/0"]
    raw_frames = RawFrames("7scenes", tmp_path / "raw", read_manifest(tmp_path / "stride1" / "7scenes")["scenes"]["room01"]["parameters"])
    frames = [f for f in raw_frames.contributing(sample) if f.frame in sample.source["segments"]["seg3d_frames"]]
    assert np.array_equal(make_annotator("slic").cloud_segments(sample, frames), sample.seg3d)
    assert not np.array_equal(runs["own"][sample.sample_id].seg3d, sample.seg3d)
    assert np.array_equal(runs["own"][sample.sample_id].seg2d, sample.seg2d)  # seg2d is the image's own either way
    report = segment_dataset(tmp_path / "stride1", "slic", raw_root=tmp_path / "raw")
    assert report.from_raw == len(runs["stride1"])
    again = {s.sample_id: s for s in read_samples(tmp_path / "stride1")}
    assert all(np.array_equal(again[k].seg3d, s.seg3d) and again[k].source["segments"] == s.source["segments"] for k, s in runs["stride1"].items())
