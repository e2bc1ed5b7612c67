"""Conversion speed of `prepare 7scenes` (format_version 2, 1 and 2 workers, default and PNG media) against
a plain per-frame numpy + Open3D script, measured in interleaved rounds in one process.

Both sides read the same synthetic 7-Scenes frames (`i2pbench.synth`), register depth into the colour
camera, back-project it, fuse each fragment of `--fragment-frames` frames in its first camera and
voxel-downsample it at 1.5 cm with colour averaging. The baseline does that and nothing more, with the
usual single voxel_down_sample of the whole fragment; `prepare` additionally resizes/quantises depth,
computes overlaps, encodes media and writes the sample and cloud tables and the manifest. `--profile`
prints where a 1-worker `prepare` spends its time. Run:
    .venv/bin/python bench/bench_prepare.py [--frames 100] [--fragment-frames 5] [--rounds 3] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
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
from i2pbench.executor import ExecutorConfig
from i2pbench.reader import SampleReader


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


class TreeCPU:
    """CPU seconds used by this process and its descendants (the spawned workers included) while
    the context is open: a thread samples /proc every 0.1 s and keeps each process's last utime+stime."""

    def __enter__(self) -> TreeCPU:
        import threading

        self._tick = os.sysconf("SC_CLK_TCK")
        self._start = self._sample()
        self._last: dict[int, float] = dict(self._start)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> dict[int, float]:
        stats, parents = {}, {}
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                try:
                    fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                parents[int(entry)] = int(fields[1])
                stats[int(entry)] = (int(fields[11]) + int(fields[12])) / self._tick
        mine, me = {}, os.getpid()
        for pid in stats:
            p = pid
            while p > 1 and p != me:
                p = parents.get(p, 0)
            if p == me:
                mine[pid] = stats[pid]
        return mine

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            self._last.update(self._sample())

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._last.update(self._sample())
        self.seconds = sum(cpu - self._start.get(pid, 0.0) for pid, cpu in self._last.items())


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


VARIANTS = {  # name: (workers, image encoding, depth encoding)
    "prepare v2, 1 worker": (1, None, None),
    "prepare v2, 2 workers": (2, None, None),
    "prepare v2 PNG media, 2 workers": (2, "png", "png"),
}


def run_prepare(raw: Path, fragment_frames: int, workers: int, image: str | None, depth: str | None) -> tuple[float, float, Path, object]:
    """Wall seconds, CPU seconds (all processes), output folder and summary of one prepare."""
    out = Path(tempfile.mkdtemp(prefix="i2p-bench-out-"))
    media = {k: v for k, v in (("image_encoding", image), ("depth_encoding", depth)) if v is not None}
    config = PrepareConfig(fragment_frames=fragment_frames, min_overlap=0.0, **media)
    executor = ExecutorConfig("process" if workers > 1 else "local", workers)
    with TreeCPU() as cpu:
        start = time.perf_counter()
        summary = prepare(CONVERTERS.get("7scenes")(raw), out, config, progress=False, executor=executor)
        wall = time.perf_counter() - start
    return wall, cpu.seconds, out, summary


STAGES = {  # stage: (module path part, function) whose cumulative times add up to it
    "voxel accumulation": [("convert/cloud.py", "add"), ("convert/cloud.py", "result")],
    "back-projection + moving points": [("convert/cloud.py", "frame_cloud")],
    "frame loading (decode, register, quantise)": [("convert/loading.py", "load_frame")],
    "overlap": [("i2pbench/geometry.py", "overlap_ratio")],
    "media encoding": [("i2pbench/imageio.py", "encode_media")],
    "cloud hashing": [("i2pbench/sample.py", "cloud_row")],
    "tables + Parquet write": [("i2pbench/store.py", "_flush"), ("i2pbench/store.py", "add")],
}


def profile_prepare(raw: Path, fragment_frames: int, frames: int, top: int = 20) -> None:
    """cProfile of a 1-worker prepare: ms per frame by stage, then the functions by own time."""
    profiler = cProfile.Profile()
    with threadpool_limits(1):
        profiler.enable()
        _, _, out, _ = run_prepare(raw, fragment_frames, 1, None, None)
        profiler.disable()
    shutil.rmtree(out)
    stats = pstats.Stats(profiler)
    cumulative = lambda where, name: sum(v[3] for k, v in stats.stats.items() if where in k[0] and k[2] == name)  # noqa: E731
    rows = [[stage, 1000 * sum(cumulative(*f) for f in functions) / frames] for stage, functions in STAGES.items()]
    print(tabulate(rows, headers=["stage (1 worker, under cProfile)", "ms per frame"], floatfmt=".1f"))
    stats.sort_stats("tottime").print_stats(top)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="frames per sequence (2 sequences)")
    parser.add_argument("--fragment-frames", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the best of each is reported")
    parser.add_argument("--raw", type=Path, default=None, help="synthetic raw data (made when absent)")
    parser.add_argument("--profile", action="store_true", help="also profile a 1-worker prepare")
    args = parser.parse_args()
    raw = args.raw or Path(tempfile.gettempdir()) / f"i2p-bench-7scenes-{2 * args.frames}"
    if not (raw / "synth.json").exists():
        from i2pbench.synth import synthesize

        with threadpool_limits(1):
            synthesize(raw, "7scenes", scenes=1, frames=args.frames, seed=0, overwrite=raw.exists())
    load_before = os.getloadavg()[0]
    times: dict[str, list[float]] = {"plain": [], **{name: [] for name in VARIANTS}}
    cpus: dict[str, list[float]] = {name: [] for name in times}
    written, samples, base_clouds = {}, {}, None
    for _ in range(args.rounds):
        with threadpool_limits(1), TreeCPU() as cpu:  # same BLAS setting as the pipeline's workers
            start = time.perf_counter()
            n_frames, base_clouds = plain_fragment_clouds(raw, args.fragment_frames, 0.015)
            times["plain"].append(time.perf_counter() - start)
        cpus["plain"].append(cpu.seconds)
        for name, variant in VARIANTS.items():
            seconds, cpu_seconds, out, summary = run_prepare(raw, args.fragment_frames, *variant)
            times[name].append(seconds)
            cpus[name].append(cpu_seconds)
            written[name] = (sum(p.stat().st_size for p in out.rglob("*.parquet")), summary.n_samples)
            if name not in samples:
                samples[name] = {s.sample_id: s for s in SampleReader(out)}
            shutil.rmtree(out)
    base, base_cpu = min(times["plain"]), min(cpus["plain"])
    rows = [["plain numpy + Open3D script (writes nothing)", n_frames, base, n_frames / base, 1.0, 1000 * base_cpu / n_frames, 1.0, "", ""]]
    for name in VARIANTS:
        best, cpu = min(times[name]), min(cpus[name])
        size, n = written[name]
        rows.append([name, n_frames, best, n_frames / best, base / best, 1000 * cpu / n_frames, base_cpu / cpu, f"{size / 1e6:.1f}", f"{size / n / 1e3:.0f}"])
    headers = ["run", "frames", "best wall s", "frames/s", "x plain (wall)", "CPU ms/frame", "x plain (CPU)", "MB written", "kB/sample"]
    print(tabulate(rows, headers=headers, floatfmt=".2f"))
    print(f"{args.rounds} interleaved rounds; {os.cpu_count()} CPUs; load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
          f"two busy processes got {parallel_capacity():.2f} CPUs' worth (2.00 = two free cores)")
    print("CPU ms/frame: all processes of the run (workers and the writing process); with W workers on W free cores the wall "
          "time approaches CPU / W, so 'x plain (CPU)' >= 1 at 2 workers means >= 2x the plain script's frames/s there")
    # Both downsample the same union of points; the grids differ (origin 0 vs the cloud's minimum).
    anchors = sorted((s for s in samples["prepare v2, 1 worker"].values() if s.frame == s.source["anchor_frame"]), key=lambda s: (s.sequence, s.frame))
    gaps = [np.median(cKDTree(c).query(s.points)[0]) for s, c in zip(anchors, base_clouds)]
    print(f"median NN distance pipeline cloud -> plain cloud: {1000 * float(np.mean(gaps)):.1f} mm (voxel 15 mm)")
    if args.profile:
        profile_prepare(raw, args.fragment_frames, n_frames)


if __name__ == "__main__":
    main()
