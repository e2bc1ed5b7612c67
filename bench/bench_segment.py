"""Cost of segmenting one I2P sample: 2D segmentation, SAM3D-style 3D fusion and GT edges, at 640x480
with clouds of 1e5 and 3e5 points, and how fusion grows with the number of fused frames.

Frames are rendered in memory with the synth renderer (a room, hand-held camera); the cloud is fused
from them in frame 0's camera at 1.5 cm (finer when a size needs more points), then capped by a seeded
subsample to exactly the size measured. Timings are medians of `--repeats` runs.

OpenBLAS is limited to one thread unless OPENBLAS_NUM_THREADS is set: the Nx3 @ 3x3 products in
`geometry.transform`/`project` gain nothing from threads and, on a busy 2-core machine, OpenBLAS's
spinning threads make them 10-40x slower. Run:
    .venv/bin/python bench/bench_segment.py [--frames 25] [--repeats 3] [--pairs 25]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402  (after the thread setting, which must precede numpy's import)
import time  # noqa: E402

import numpy as np  # noqa: E402
from tabulate import tabulate  # noqa: E402

from i2pbench.convert.hooks import ContributingFrame  # noqa: E402
from i2pbench.geometry import backproject, invert, transform  # noqa: E402
from i2pbench.sample import Sample  # noqa: E402
from i2pbench.segment import EdgeConfig, FusionConfig, LabelledView, compute_edges, fuse_segments, make_annotator, make_segmenter  # noqa: E402
from i2pbench.synth.config import SynthConfig  # noqa: E402
from i2pbench.synth.render import PinholeCamera, render_view  # noqa: E402
from i2pbench.synth.scene import build_room  # noqa: E402
from i2pbench.synth.trajectories import HandheldPath  # noqa: E402

CAMERA = PinholeCamera(525.0, 525.0, 319.5, 239.5, 640, 480)


def render_frames(n: int, seed: int = 0) -> list[ContributingFrame]:
    """n consecutive hand-held frames (every 2nd frame of the path), posed in frame 0's camera."""
    config = SynthConfig()
    rng = np.random.default_rng(seed)
    scene, centre = build_room(rng, config)
    path = HandheldPath(centre, config, rng)
    poses = [path.pose(2.0 * k) for k in range(n)]
    frames = []
    for k, T in enumerate(poses):
        view = render_view(scene, CAMERA, T, config.shading_ambient)
        frames.append(ContributingFrame(k, view.rgb, view.depth, CAMERA.K, invert(poses[0]) @ T))
    return frames


def fuse_cloud(frames: list[ContributingFrame], n_points: int, seed: int = 0) -> np.ndarray:
    """A cloud of exactly n_points from the frames' depth (voxel 1.5 cm, or finer when too few)."""
    parts = [transform(f.T_cloud_cam, backproject(f.depth_m, f.K)[0].astype(np.float64)) for f in frames]
    raw = np.concatenate(parts)
    for voxel in (0.015, 0.01, 0.007, 0.005):
        _, first = np.unique(np.floor(raw / voxel).astype(np.int64), axis=0, return_index=True)
        if len(first) >= n_points:
            break
    rng = np.random.default_rng(seed)
    return raw[np.sort(rng.choice(first, n_points, replace=False))].astype(np.float32)


def timed(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=25, help="frames of the fragment (2D3D-MATR fuses 25)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pairs", type=int, default=25, help="images paired with one fragment (25 at stride 1)")
    args = parser.parse_args()
    frames = render_frames(args.frames)
    image = frames[args.frames // 2]

    rows = []
    labels = {}
    for name in ("felzenszwalb", "slic"):
        segmenter = make_segmenter(name)
        seconds, out = timed(lambda: segmenter.segment(image.image), args.repeats)
        labels[name] = [segmenter.segment(f.image) for f in frames]
        counts = [int(lab.max()) for lab in labels[name]]
        rows.append([name, f"{seconds:.3f}", f"{min(counts)}-{max(counts)}"])
    print("2D segmentation of one 640x480 image")
    print(tabulate(rows, headers=["segmenter", "s / image", "regions per frame"], tablefmt="github"))

    views = [LabelledView(lab, f.K, invert(f.T_cloud_cam), f.depth_m) for lab, f in zip(labels["felzenszwalb"], frames)]
    T_image = invert(image.T_cloud_cam)
    seg2d = labels["felzenszwalb"][args.frames // 2]
    rows = []
    for n_points in (100_000, 300_000):
        points = fuse_cloud(frames, n_points)
        edge_s, _ = timed(lambda: compute_edges(seg2d, points, np.zeros(n_points, np.int32), T_image, CAMERA.K, image.depth_m, EdgeConfig()), args.repeats)
        for n_frames in sorted({1, 6, 12, args.frames}):
            chosen = [views[k] for k in np.linspace(0, args.frames - 1, n_frames).round().astype(int)]
            fuse_s, seg3d = timed(lambda: fuse_segments(points, chosen, FusionConfig(max_frames=n_frames)), args.repeats)
            edges = compute_edges(seg2d, points, seg3d, T_image, CAMERA.K, image.depth_m)
            rows.append([f"{n_points:.0e}", n_frames, f"{fuse_s:.3f}", f"{fuse_s / n_frames:.3f}", f"{edge_s:.3f}", int(seg3d.max()) + 1, len(edges)])
    print("\n3D fusion (labels given) and GT edges, felzenszwalb labels")
    print(tabulate(rows, headers=["points", "fused frames", "fusion s", "fusion s / frame", "edges s", "3D segments", "edges"], tablefmt="github"))

    rows = []
    for n_points in (100_000, 300_000):
        points = fuse_cloud(frames, n_points)
        sample = Sample("bench", "room", "seq", image.frame, "test", image.image, CAMERA.K, points,
                        np.zeros((n_points, 3), np.uint8), T_image, depth=np.round(image.depth_m * 1000).astype(np.uint16))
        for name in ("felzenszwalb", "slic"):
            annotator = make_annotator(name)  # default: fuses at most 12 of the fragment's frames
            cold, _ = timed(lambda: make_annotator(name)(sample, frames), 1)
            annotator(sample, frames)
            warm, _ = timed(lambda: annotator(sample, frames), args.repeats)
            amortised = (cold + (args.pairs - 1) * warm) / args.pairs
            rows.append([f"{n_points:.0e}", name, f"{cold:.2f}", f"{warm:.3f}", f"{amortised:.3f}"])
    print(f"\nWhole annotation (2D + fusion of at most 12 of the {args.frames} frames + edges) per sample")
    headers = ["points", "segmenter", "first sample of a fragment s", "next sample s (labels, 3D cached)", f"mean s / sample, {args.pairs} pairs"]
    print(tabulate(rows, headers=headers, tablefmt="github"))


if __name__ == "__main__":
    main()
