"""Conversion speed of `prepare 7scenes` on one scene (1 worker in this process; 2 workers on the
process and Ray back ends) against a plain per-frame numpy + Open3D script, in interleaved rounds in one
process; the CPU time of every run (all its processes) says how many cores it really had.

Both sides read the same synthetic 7-Scenes scene (`i2pbench.synth`: 2 sequences of `--frames` frames),
register depth into the colour camera, back-project it, fuse each fragment of `--fragment-frames` frames
in its first camera and voxel-downsample it at 1.5 cm with colour averaging. The baseline does that and
saves each fragment's cloud (`.npy`), with the usual single voxel_down_sample of the whole fragment;
`prepare` additionally resizes/quantises depth, computes overlaps, encodes media and writes the sample
and cloud tables and the manifest. The 2-worker outputs are checked byte for byte against the 1-worker
one. `--profile` prints where a 1-worker `prepare` spends its time. Run:
    .venv/bin/python bench/bench_prepare.py [--frames 100] [--fragment-frames 5] [--rounds 2] [--profile]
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
from i2pbench.executor import ExecutorConfig, ensure_ray
from i2pbench.geometry import transform
from i2pbench.manifest import sha256_file
from i2pbench.reader import SampleReader


def plain_fragment_clouds(raw: Path, fragment_frames: int, voxel: float, out: Path) -> tuple[int, list[np.ndarray]]:
    """The baseline: a straightforward script, frame by frame, one Open3D downsample per fragment, each
    fragment's points and colours saved to `out`."""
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
            down = fused.voxel_down_sample(voxel)
            clouds.append(np.asarray(down.points))
            np.save(out / f"{seq.parent.name}-{seq.name}-{start:06d}.npy", np.hstack([clouds[-1], np.asarray(down.colors)]))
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


VARIANTS = {  # name: executor
    "prepare, 1 worker (local)": ExecutorConfig("local", 1),
    "prepare, 2 workers (process)": ExecutorConfig("process", 2),
    "prepare, 2 workers (ray)": ExecutorConfig("ray", 2),
}


def run_prepare(raw: Path, fragment_frames: int, executor: ExecutorConfig) -> tuple[float, float, Path, object]:
    """Wall seconds, CPU seconds (all processes), output folder and summary of one prepare."""
    out = Path(tempfile.mkdtemp(prefix="i2p-bench-out-"))
    config = PrepareConfig(fragment_frames=fragment_frames, min_overlap=0.0)
    with TreeCPU() as cpu:
        start = time.perf_counter()
        summary = prepare(CONVERTERS.get("7scenes")(raw), out, config, progress=False, executor=executor)
        wall = time.perf_counter() - start
    return wall, cpu.seconds, out, summary


def digests(root: Path) -> dict[str, str]:
    """SHA-256 of every file under a data root, the manifest included."""
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(root.rglob("*")) if p.is_file()}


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
        _, _, out, _ = run_prepare(raw, fragment_frames, ExecutorConfig("local", 1))
        profiler.disable()
    shutil.rmtree(out)
    stats = pstats.Stats(profiler)
    cumulative = lambda where, name: sum(v[3] for k, v in stats.stats.items() if where in k[0] and k[2] == name)  # noqa: E731
    rows = [[stage, 1000 * sum(cumulative(*f) for f in functions) / frames] for stage, functions in STAGES.items()]
    print(tabulate(rows, headers=["stage (1 worker, under cProfile)", "ms per frame"], floatfmt=".1f"))
    stats.sort_stats("tottime").print_stats(top)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="frames per sequence (one scene of 2 sequences)")
    parser.add_argument("--fragment-frames", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds; the best of each is reported")
    parser.add_argument("--raw", type=Path, default=None, help="synthetic raw data (made when absent)")
    parser.add_argument("--profile", action="store_true", help="also profile a 1-worker prepare")
    args = parser.parse_args()
    raw = args.raw or Path(tempfile.gettempdir()) / f"i2p-bench-7scenes-{2 * args.frames}"
    if not (raw / "synth.json").exists():
        from i2pbench.synth import synthesize

        with threadpool_limits(1):
            synthesize(raw, "7scenes", scenes=1, frames=args.frames, seed=0, overwrite=raw.exists())
    capacity_before = parallel_capacity()
    start = time.perf_counter()
    ensure_ray(VARIANTS["prepare, 2 workers (ray)"])  # once per process, as in a CLI call: reported apart
    ray_start = time.perf_counter() - start
    with TreeCPU() as idle:  # Ray's own processes are this process's children: counted in every run's CPU
        time.sleep(3)
    load_before = os.getloadavg()[0]
    times: dict[str, list[float]] = {"plain": [], **{name: [] for name in VARIANTS}}
    cpus: dict[str, list[float]] = {name: [] for name in times}
    written, samples, same, tasks, base_clouds = {}, {}, {}, {}, None
    for _ in range(args.rounds):
        with tempfile.TemporaryDirectory(prefix="i2p-bench-plain-") as plain_out, threadpool_limits(1), TreeCPU() as cpu:  # BLAS as in the workers
            start = time.perf_counter()
            n_frames, base_clouds = plain_fragment_clouds(raw, args.fragment_frames, 0.015, Path(plain_out))
            times["plain"].append(time.perf_counter() - start)
        cpus["plain"].append(cpu.seconds)
        reference = None
        for name, executor in VARIANTS.items():
            seconds, cpu_seconds, out, summary = run_prepare(raw, args.fragment_frames, executor)
            times[name].append(seconds)
            cpus[name].append(cpu_seconds)
            written[name] = (sum(p.stat().st_size for p in out.rglob("*.parquet")), summary.n_samples)
            tasks[name] = f"{summary.tasks} on {summary.workers}"
            files = digests(out)
            reference = reference or files
            same[name] = same.get(name, True) and files == reference
            if name not in samples:
                samples[name] = {s.sample_id: s for s in SampleReader(out)}
            shutil.rmtree(out)
    ensure_ray(VARIANTS["prepare, 2 workers (ray)"]).shutdown()  # before forking the capacity probe
    base, base_cpu = min(times["plain"]), min(cpus["plain"])
    one = min(times["prepare, 1 worker (local)"])
    rows = [["plain numpy + Open3D script (saves its fragment clouds)", n_frames, base, cpus["plain"][times["plain"].index(base)] / base, "", 1.0, "", 1000 * base_cpu / n_frames, "", ""]]
    for name in VARIANTS:
        best = min(times[name])
        cpu = cpus[name][times[name].index(best)]
        size, _ = written[name]
        rows.append([name, n_frames, best, cpu / best, tasks[name], base / best, one / best, 1000 * min(cpus[name]) / n_frames, f"{size / 1e6:.1f}", "yes" if same[name] else "NO"])
    headers = ["run", "frames", "best wall s", "cores used", "tasks on workers", "x plain", "x 1 worker", "CPU ms/frame", "MB written", "same bytes as 1 worker"]
    print(tabulate(rows, headers=headers, floatfmt=".2f"))
    print(f"{args.rounds} interleaved rounds (best of each); {os.cpu_count()} CPUs; load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
          f"two busy processes got {capacity_before:.2f} CPUs' worth before, {parallel_capacity():.2f} after (2.00 = two free cores); Ray start-up {ray_start:.1f} s (once per process, not in its row); "
          f"idle Ray uses {idle.seconds / 3:.2f} cores (counted in every row's CPU)")
    print("cores used: CPU seconds of all the run's processes / its wall seconds (of its best round): the cores it really had; "
          "with W workers on W free cores the wall time approaches the CPU time / W")
    # Both downsample the same union of points; the grids differ (origin 0 vs the cloud's minimum).
    anchors = sorted((s for s in samples["prepare, 1 worker (local)"].values() if s.frame == s.source["anchor_frame"]), key=lambda s: (s.sequence, s.frame))
    gaps = [np.median(cKDTree(c).query(transform(s.T_cam_from_cloud, s.points))[0]) for s, c in zip(anchors, base_clouds)]
    print(f"median NN distance pipeline cloud (in its anchor camera) -> plain cloud: {1000 * float(np.mean(gaps)):.1f} mm (voxel 15 mm)")
    if args.profile:
        profile_prepare(raw, args.fragment_frames, n_frames)


if __name__ == "__main__":
    main()
