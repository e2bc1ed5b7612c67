"""Reading speed and size: the Parquet store (format_version 1, and 2 in each media encoding) against
per-frame PNG + .npy files holding the same data, on synthetic and on real images.

Every reader decodes image, depth, points and colours to numpy arrays. Samples come in fragments of
`--fragment` images sharing one cloud (format_version 2 stores it once; v1 and the per-frame files once
per image); `--fragment 1` gives every sample its own cloud. Sequential reads iterate a `SampleReader`,
random reads take `I2PDataset[k]` in a shuffled order (per-frame files read the same either way). The
variants are timed in interleaved rounds in one process; the best round is reported. Run:
    .venv/bin/python bench/bench_store.py [--samples 40] [--points 100000] [--fragment 5] [--rounds 3] [--real ../shared/realdata]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from tabulate import tabulate

from i2pbench import imageio
from i2pbench.format import MediaEncoding
from i2pbench.geometry import backproject
from i2pbench.reader import SampleReader
from i2pbench.sample import Sample
from i2pbench.store import DatasetWriter
from i2pbench.toy import toy_sample
from i2pbench.torch_dataset import I2PDataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from v1_store import write_v1_scene  # noqa: E402  (the format_version 1 writer lives with the tests)

REAL = Path(__file__).resolve().parents[2] / "shared" / "realdata"
V2_VARIANTS = {"v2 png": ("png", "png"), "v2 raw-zstd": ("raw-zstd", "raw-zstd"), "v2 default (raw-lz4 / raw-zstd)": (MediaEncoding.image, MediaEncoding.depth), "v2 raw-lz4": ("raw-lz4", "raw-lz4"), "v2 raw": ("raw", "raw")}


def real_frames(root: Path) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(RGB image, uint16 depth, depth units per metre) of the real 640x480 colour+depth pairs
    (7-Scenes stairs, RGB-D Scenes v2 scene_01, TUM fr3)."""
    scales = [1000.0 if "7scenes" in c else 10000.0 if "rgbd_scenes" in c else 5000.0 for c in _files(root, "colour")]
    return [(imageio.read_rgb(c), imageio.read_gray16(d), s) for c, d, s in zip(_files(root, "colour"), _files(root, "depth"), scales)]


def make_samples(n: int, points: int, fragment: int, real: Path | None) -> list[Sample]:
    """n samples of 640x480 image + depth with `points`-point clouds, `fragment` samples per cloud;
    images and depth from the real files when `real` is given (clouds back-projected from them)."""
    frames = real_frames(real) if real else None
    rng = np.random.default_rng(0)
    samples = []
    for k in range(n):
        s = toy_sample(k % 4, frame=k)
        if frames:
            s.image, s.depth, s.depth_scale = frames[k % len(frames)]
        if k % fragment == 0:
            if frames:
                cam, uv = backproject(s.depth_m, s.intrinsics)
                pick = rng.integers(0, len(cam), points)
                cloud = (cam[pick] + rng.normal(0, 0.002, (points, 3))).astype(np.float32), s.image[uv[pick, 1].astype(int), uv[pick, 0].astype(int)]
            else:
                base = toy_sample(0)
                pick = rng.integers(0, len(base.points), points)
                cloud = (base.points[pick] + rng.normal(0, 0.01, (points, 3))).astype(np.float32), base.colors[pick]
        s.points, s.colors = cloud
        samples.append(s)
    return samples


def write_files(root: Path, samples: list[Sample]) -> list[Path]:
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


def ok(s: Sample) -> int:
    return int(s.image.shape[0] > 0 and s.depth.shape[0] > 0 and len(s.points) == len(s.colors))


def read_store(root: Path) -> int:
    return sum(ok(s) for s in SampleReader(root))


def read_random(root: Path, order: np.ndarray) -> int:
    dataset = I2PDataset(SampleReader(root))
    return sum(ok(dataset[int(k)]) for k in order)


def write_stores(tmp: Path, samples: list[Sample]) -> dict[str, Path]:
    roots = {"v1 (PNG, nested clouds)": tmp / "v1"}
    write_v1_scene(roots["v1 (PNG, nested clouds)"], "bench", "scene", samples)
    for name, (image, depth) in V2_VARIANTS.items():
        roots[name] = tmp / name.replace(" ", "_").replace("/", "")
        with DatasetWriter(roots[name], "bench", "bench", "1", {}, media=MediaEncoding(image, depth)).scene("scene") as sw:
            for k in range(0, len(samples)):
                sw.add(samples[k])
    return roots


def size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and p.suffix in (".parquet", ".png", ".npy", ".json") and p.name != "manifest.json")


def bench(samples: list[Sample], rounds: int, label: str) -> list[list]:
    n = len(samples)
    order = np.random.default_rng(1).permutation(n)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        roots = write_stores(tmp, samples)
        dirs = write_files(tmp / "files", samples)
        readers = {"per-frame PNG + .npy": (lambda: read_files(dirs), lambda: read_files([dirs[k] for k in order]))}
        readers.update({name: (lambda r=root: read_store(r), lambda r=root: read_random(r, order)) for name, root in roots.items()})
        times = {name: ([], []) for name in readers}
        for _ in range(rounds):  # interleaved, so that machine noise hits every reader alike
            for name, fns in readers.items():
                for fn, out in zip(fns, times[name]):
                    start = time.perf_counter()
                    assert fn() == n
                    out.append(time.perf_counter() - start)
        sizes = {name: size(root) for name, root in roots.items()} | {"per-frame PNG + .npy": size(tmp / "files")}
    files_seq = min(times["per-frame PNG + .npy"][0])
    rows = []
    for name, (seq, rnd) in times.items():
        rows.append([label, name, 1000 * min(seq) / n, 1000 * min(rnd) / n, files_seq / min(seq), min(seq) / min(rnd), sizes[name] / n / 1e3])
    return rows


def media_table(root: Path, rounds: int) -> list[list]:
    """Per medium of the real files: stored size (share of the raw pixels) and decode time of one image
    read from a one-row Parquet row group, for each media encoding (the measurement behind the default)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from i2pbench.format import MEDIA_ENCODINGS

    frames = real_frames(root)
    colour = list(zip((f[0] for f in frames), _files(root, "colour")))
    kinds = {
        "colour from PNG (RGB-D v2, TUM)": [(a, c) for a, c in colour if c.endswith(".png")],
        "colour from JPEG (7-Scenes)": [(a, c) for a, c in colour if c.endswith(".jpg")],
        "depth (all three)": [(f[1], d) for f, d in zip(frames, _files(root, "depth"))],
    }
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind, arrays in kinds.items():
            raw = sum(a.nbytes for a, _ in arrays)
            for encoding, codec in MEDIA_ENCODINGS.items():
                blobs = [imageio.encode_media(a, encoding, Path(path).read_bytes()) for a, path in arrays]
                path = Path(tmp) / f"{encoding}.parquet"
                pq.write_table(pa.table({"m": pa.array(blobs, pa.binary())}), path, compression=codec, row_group_size=1, use_dictionary=False, write_statistics=False)
                handle, best = pq.ParquetFile(path), float("inf")
                for _ in range(rounds):
                    start = time.perf_counter()
                    for g, (a, _) in enumerate(arrays):
                        value = handle.read_row_group(g).column(0).chunk(0)[0].as_buffer()
                        assert np.array_equal(imageio.decode_media(value, encoding, a.shape, a.dtype), imageio.decode_media(blobs[g], encoding, a.shape, a.dtype))
                    best = min(best, (time.perf_counter() - start) / len(arrays))
                rows.append([kind, encoding, path.stat().st_size / raw, 1000 * best])
    return rows


def _files(root: Path, kind: str) -> list[str]:
    """The real files behind `real_frames`, colour or depth, in the same order."""
    colour = [*sorted(root.glob("7scenes/**/*.color.jpg")), *sorted(root.glob("rgbd_scenes_v2/**/*-color.png")), *sorted(root.glob("tum_rgbd/**/TUM_color.png"))]
    if kind == "colour":
        return [str(c) for c in colour]
    return [str(c).replace("color.jpg", "depth.png").replace("-color.png", "-depth.png").replace("TUM_color", "TUM_depth") for c in colour]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--points", type=int, default=100000)
    parser.add_argument("--fragment", type=int, default=5, help="samples sharing one cloud")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--real", type=Path, default=REAL, help="real samples folder (skipped when absent)")
    args = parser.parse_args()
    rows = bench(make_samples(args.samples, args.points, args.fragment, None), args.rounds, "synthetic")
    if args.real.is_dir():
        rows += bench(make_samples(args.samples, args.points, args.fragment, args.real), args.rounds, "real")
    headers = ["images", "store", "ms/sample seq", "ms/sample random", "x files (seq)", "random/seq speed", "kB/sample"]
    print(f"{args.samples} samples of 640x480 image + depth + {args.points} points, {args.fragment} samples per cloud, best of {args.rounds} interleaved rounds")
    print(tabulate(rows, headers=headers, floatfmt=".2f"))
    if args.real.is_dir():
        print("\nMedia encodings on the real files (size as a share of the raw pixels; decode = read + decode one image):")
        print(tabulate(media_table(args.real, args.rounds), headers=["medium", "encoding", "size / raw", "ms decode"], floatfmt=".3f"))


if __name__ == "__main__":
    main()
