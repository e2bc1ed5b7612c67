"""Reading speed: the Parquet sample store against per-frame PNG + .npy files holding the same data.

Both sides decode image, depth, points and colours to numpy arrays. Run:
    .venv/bin/python bench/bench_store.py [--samples 48] [--points 100000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from i2pbench.reader import SampleReader
from i2pbench.store import DatasetWriter
from i2pbench.toy import toy_sample


def make_samples(n: int, points: int):
    base = toy_sample(0)
    rng = np.random.default_rng(0)
    for k in range(n):
        s = toy_sample(k % 4, frame=k)
        idx = rng.integers(0, len(base.points), points)
        s.points = (base.points[idx] + rng.normal(0, 0.01, (points, 3))).astype(np.float32)
        s.colors = base.colors[idx]
        yield s


def write_files(root: Path, samples) -> list[Path]:
    dirs = []
    for s in samples:
        d = root / f"{s.frame:06d}"
        d.mkdir(parents=True)
        cv2.imwrite(str(d / "color.png"), cv2.cvtColor(s.image, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(d / "depth.png"), s.depth)
        np.save(d / "points.npy", s.points)
        np.save(d / "colors.npy", s.colors)
        (d / "meta.json").write_text(json.dumps({"K": s.intrinsics.tolist(), "T": s.T_cam_from_cloud.tolist(), "depth_scale": s.depth_scale}))
        dirs.append(d)
    return dirs


def read_files(dirs: list[Path]) -> int:
    n = 0
    for d in dirs:
        image = cv2.cvtColor(cv2.imread(str(d / "color.png"), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        depth = cv2.imread(str(d / "depth.png"), cv2.IMREAD_UNCHANGED)
        points, colors = np.load(d / "points.npy"), np.load(d / "colors.npy")
        meta = json.loads((d / "meta.json").read_text())
        n += int(image.shape[0] > 0 and depth.shape[0] > 0 and len(points) == len(colors) and len(meta["K"]) == 3)
    return n


def read_store(root: Path) -> int:
    return sum(int(s.image.shape[0] > 0 and s.depth.shape[0] > 0 and len(s.points) == len(s.colors)) for s in SampleReader(root))


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=48)
    parser.add_argument("--points", type=int, default=100000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        writer = DatasetWriter(tmp / "store", "bench", "bench", "1", {})
        with writer.scene("scene") as sw:
            for s in make_samples(args.samples, args.points):
                sw.add(s)
        dirs = write_files(tmp / "files", make_samples(args.samples, args.points))
        assert read_store(tmp / "store") == read_files(dirs) == args.samples
        # Alternate the two readers so that machine noise hits both alike.
        t_files, t_store = [], []
        for _ in range(args.repeats):
            t_files.append(best_of(lambda: read_files(dirs), 1))
            t_store.append(best_of(lambda: read_store(tmp / "store"), 1))
        files_rate, store_rate = args.samples / min(t_files), args.samples / min(t_store)
        store_mb = sum(p.stat().st_size for p in (tmp / "store").rglob("*.parquet")) / 1e6
        files_mb = sum(p.stat().st_size for p in (tmp / "files").rglob("*") if p.is_file()) / 1e6
    print(f"{args.samples} samples of 640x480 image + depth + {args.points} points, best of {args.repeats}")
    print(f"per-frame PNG+npy : {files_rate:7.1f} samples/s  ({files_mb:.0f} MB on disk)")
    print(f"Parquet store     : {store_rate:7.1f} samples/s  ({store_mb:.0f} MB on disk)")
    print(f"ratio store/files : {store_rate / files_rate:.2f}x")


if __name__ == "__main__":
    main()
