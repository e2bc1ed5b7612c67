"""Conversion speed of `prepare 7scenes` (1 and 2 workers) against a plain per-frame numpy + Open3D script.

Both sides read the same synthetic 7-Scenes frames (`i2pbench.synth`), register depth into the colour
camera, back-project it, fuse each fragment of `--fragment-frames` frames in its first camera and
voxel-downsample it at 1.5 cm with colour averaging. The baseline does that and nothing more, with the
usual single voxel_down_sample of the whole fragment; `prepare` additionally resizes/quantises depth,
computes overlaps, encodes PNGs and writes Parquet parts and the manifest. Run:
    .venv/bin/python bench/bench_prepare.py [--frames 50] [--fragment-frames 25] [--raw /tmp/i2p-bench-7s]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree
from tabulate import tabulate
from threadpoolctl import threadpool_limits

from i2pbench.convert import PrepareConfig, CONVERTERS
from i2pbench.convert.pipeline import prepare
from i2pbench.reader import SampleReader

K_COLOUR = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])
K_DEPTH = np.array([[585.0, 0, 320.0], [0, 585.0, 240.0], [0, 0, 1]])


def plain_fragment_clouds(raw: Path, fragment_frames: int, voxel: float) -> tuple[int, list[np.ndarray]]:
    """The baseline: a straightforward script, frame by frame, one Open3D downsample per fragment."""
    import open3d as o3d

    frames, clouds = 0, []
    for seq in sorted(p for p in raw.glob("*/seq-*") if p.is_dir()):
        poses = sorted(seq.glob("frame-*.pose.txt"))
        for start in range(0, len(poses), fragment_frames):
            window = poses[start : start + fragment_frames]
            anchor_inv = np.linalg.inv(np.loadtxt(window[0]))
            fused = o3d.geometry.PointCloud()
            for pose_file in window:
                stem = str(pose_file)[: -len(".pose.txt")]
                rgb = cv2.cvtColor(cv2.imread(stem + ".color.png"), cv2.COLOR_BGR2RGB)
                raw_depth = cv2.imread(stem + ".depth.png", cv2.IMREAD_UNCHANGED).astype(np.float64)
                raw_depth[raw_depth == 65535] = 0
                v, u = np.nonzero(raw_depth)
                z = raw_depth[v, u] / 1000.0
                # depth camera -> colour camera, nearest depth wins
                uc = np.round((u - 320) * 525 / 585 + 320).astype(int)
                vc = np.round((v - 240) * 525 / 585 + 240).astype(int)
                ok = (uc >= 0) & (uc < 640) & (vc >= 0) & (vc < 480)
                depth = np.full(480 * 640, np.inf)
                np.minimum.at(depth, vc[ok] * 640 + uc[ok], z[ok])
                depth = depth.reshape(480, 640)
                v, u = np.nonzero(np.isfinite(depth) & (depth < 6.0))
                z = depth[v, u]
                cam = np.stack([(u - 320) * z / 525, (v - 240) * z / 525, z], 1)
                T = anchor_inv @ np.loadtxt(pose_file)
                pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cam @ T[:3, :3].T + T[:3, 3]))
                pcd.colors = o3d.utility.Vector3dVector(rgb[v, u] / 255.0)
                fused += pcd
                frames += 1
            clouds.append(np.asarray(fused.voxel_down_sample(voxel).points))
    return frames, clouds


def _busy(_: int) -> float:
    start = time.perf_counter()
    sum(range(5_000_000))
    return time.perf_counter() - start


def parallel_capacity() -> float:
    """How many processes' worth of CPU two busy processes get together (2.0 on an idle dual core)."""
    import multiprocessing

    alone = _busy(0)
    with multiprocessing.get_context("fork").Pool(2) as pool:
        together = max(pool.map(_busy, [0, 1]))
    return 2 * alone / together


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50, help="frames per sequence (2 sequences)")
    parser.add_argument("--fragment-frames", type=int, default=25)
    parser.add_argument("--raw", type=Path, default=Path(tempfile.gettempdir()) / "i2p-bench-7scenes")
    args = parser.parse_args()

    if not (args.raw / "synth.json").exists():
        from i2pbench.synth import synthesize

        with threadpool_limits(1):
            synthesize(args.raw, "7scenes", scenes=1, frames=args.frames, seed=0, overwrite=args.raw.exists())
    rows, samples = [], {}
    load_before = os.getloadavg()[0]
    with threadpool_limits(1):  # same BLAS setting as the pipeline's workers
        start, cpu = time.perf_counter(), time.process_time()
        n_frames, base_clouds = plain_fragment_clouds(args.raw, args.fragment_frames, 0.015)
        base_s, base_cpu = time.perf_counter() - start, time.process_time() - cpu
    rows.append(["plain numpy + Open3D script (writes nothing)", n_frames, base_s, n_frames / base_s, 1.0, f"{base_cpu:.2f}", "1.00", 0, int(np.mean([len(c) for c in base_clouds]))])
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="i2p-bench-out-"))
        config = PrepareConfig(fragment_frames=args.fragment_frames, workers=workers, min_overlap=0.0)
        start, cpu = time.perf_counter(), time.process_time()
        summary = prepare(CONVERTERS.get("7scenes")(args.raw), out, config, progress=False)
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        samples[workers] = {s.sample_id: s for s in SampleReader(out)}
        written = sum(p.stat().st_size for p in out.rglob("*.parquet"))
        points = int(np.mean([len(s.points) for s in samples[workers].values()]))
        # With workers the CPU time of the worker processes is not visible from here: only wall time counts.
        cpu_cells = [f"{cpu:.2f}", f"{base_cpu / cpu:.2f}"] if workers == 1 else ["(in workers)", ""]
        rows.append([f"prepare 7scenes, {workers} worker(s), {written / 1e6:.0f} MB written", n_frames, seconds, n_frames / seconds, base_s / seconds, *cpu_cells, summary.n_samples, points])
        shutil.rmtree(out)
    headers = ["run", "frames", "wall s", "frames/s", "wall speed-up", "CPU s", "CPU speed-up", "samples", "mean cloud points"]
    print(tabulate(rows, headers=headers, floatfmt=".2f"))
    print(f"{os.cpu_count()} CPUs; load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
          f"two busy processes got {parallel_capacity():.2f} CPUs' worth (2.00 = two free cores)")
    # Both downsample the same union of points; the grids differ (origin 0 vs the cloud's minimum).
    anchors = [s for s in samples[1].values() if s.frame == s.source["anchor_frame"]]
    gaps = [np.median(cKDTree(c).query(s.points)[0]) for s, c in zip(sorted(anchors, key=lambda s: (s.sequence, s.frame)), base_clouds)]
    print(f"median NN distance pipeline cloud -> plain cloud: {1000 * float(np.mean(gaps)):.1f} mm (voxel 15 mm)")


if __name__ == "__main__":
    main()
