"""Benchmark of the `matr` method: inference latency per stage and peak memory, and training samples/s,
for the `tiny` preset at its own input size and on a 640x480 image with 3e4 points, and for the
`paper` preset on the latter at both fidelities (official: its default, with neighbour limits
calibrated on the case's samples; project: the layers before the fidelity switch), untrained weights
(the cost does not depend on them).

Run: .venv/bin/python bench/bench_matr.py [--device cpu] [--repeats 3] [--train-steps 6] [--threads 0]
Inputs are synthetic rooms (`i2pbench synth` + the 7scenes converter) made in a temporary folder.
Every case runs in its own spawned process, so "peak MB" is that process's peak resident memory
(CPU; on CUDA the peak allocated GPU memory); "MB before" is the same figure with torch, the samples
and the model loaded, before the first prediction. Latencies are medians over the repeats after one warm-up;
the `predict` stages: preprocess (resize, point subsample, KPConv pyramid), backbones, coarse_matching
(transformer, patch pyramid, patch-node matching), fine_matching. Prints a table, asserts nothing.
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from tabulate import tabulate

STAGES = ("preprocess", "backbones", "coarse_matching", "fine_matching")
CASES = [  # label, config keys, stored image width, height, cloud points
    ("tiny @ 160x120, 6e3 pts", {"preset": "tiny"}, 160, 120, 6000),
    ("tiny @ 640x480, 3e4 pts", {"preset": "tiny"}, 640, 480, 30000),
    ("paper, project fidelity @ 640x480, 3e4 pts", {"preset": "paper", "fidelity": "project"}, 640, 480, 30000),
    ("paper, official fidelity @ 640x480, 3e4 pts", {"preset": "paper"}, 640, 480, 30000),
]


def make_data(root: Path, width: int, height: int, points: int, frames: int = 8) -> Path:
    """One synthetic room (two sequences of `frames` frames, one 4-frame fragment per image pair)
    prepared at width x height."""
    from i2pbench.convert import CONVERTERS, PrepareConfig
    from i2pbench.convert.pipeline import prepare
    from i2pbench.synth import synthesize

    raw = root / f"raw_{frames}"
    if not raw.exists():
        synthesize(raw, "7scenes", scenes=1, frames=frames, seed=0)
    out = root / f"data_{width}x{height}_{points}_{frames}"
    config = PrepareConfig(fragment_frames=4, stride=2, width=width, height=height, voxel=0.01, max_points=points)
    prepare(CONVERTERS.get("7scenes")(raw), out, config, None, progress=False)
    return out


def run_case(args: tuple) -> dict:
    """Latency, peak memory and training throughput of one case (in a fresh process)."""
    keys, data, device, repeats, train_steps, threads = args
    import torch

    from i2pbench.method import view_fields, SampleView
    from i2pbench.methods.matr import Matr, MatrConfig
    from i2pbench.methods.matr.data import collate, prepare_training_pair
    from i2pbench.methods.matr.train import build_training, with_calibrated_limits
    from i2pbench.reader import SampleReader

    if threads:
        torch.set_num_threads(threads)
    samples = list(SampleReader(data))
    config = MatrConfig(**keys, fine_threshold=0.0)  # untrained weights: let the fine stage produce pairs
    config = with_calibrated_limits(config, samples, range(len(samples)), 0)
    method = Matr(config)
    method.device = device
    method.model, optimizer, _ = build_training(config, 0, torch.device(device))
    method.model.eval()
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    before = peak_mb(device)  # the process with torch, the samples and the model, before any prediction
    times = {s: [] for s in STAGES}
    points = []
    for k in range(repeats + 1):
        pred = method.predict(SampleView(view_fields(samples[k % len(samples)], set())), np.eye(4))
        if k:  # the first call warms up
            for s in STAGES:
                times[s].append(pred.timings.get(s, 0.0))
            points.append(len(samples[k % len(samples)].points))
    inference_peak = peak_mb(device)
    method.model.train()
    rng = np.random.default_rng(0)
    start, steps = time.perf_counter(), 0
    for k in range(train_steps):
        batch = collate([prepare_training_pair(samples[k % len(samples)], config, rng, augment=True)])
        losses = method.model.losses(batch.to(device))
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
        steps += 1
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    return {
        "stages": {s: float(np.median(v)) for s, v in times.items()},
        "before_mb": before,
        "inference_peak_mb": inference_peak,
        "training_peak_mb": peak_mb(device),
        "train_samples_per_s": steps / seconds if steps else float("nan"),
        "points": int(np.median(points)),
        "threads": torch.get_num_threads(),
    }


def peak_mb(device: str) -> float:
    """Peak resident memory of this process (CPU) or peak allocated GPU memory, in MB."""
    if device.startswith("cuda"):
        import torch

        return torch.cuda.max_memory_allocated() / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=3, help="timed predictions per case (after one warm-up)")
    parser.add_argument("--train-steps", type=int, default=6, help="training steps per case (0 = skip)")
    parser.add_argument("--paper-train-steps", type=int, default=2, help="training steps of the paper preset")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    args = parser.parse_args()
    rows = []
    context = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        for label, keys, width, height, points in CASES:
            data = make_data(Path(tmp), width, height, points)
            steps = args.paper_train_steps if keys["preset"] == "paper" else args.train_steps
            with context.Pool(1) as pool:
                r = pool.apply(run_case, ((keys, data, args.device, args.repeats, steps, args.threads),))
            ms = {s: 1000 * r["stages"][s] for s in STAGES}
            rows.append([label, r["points"], *ms.values(), sum(ms.values()), r["before_mb"], r["inference_peak_mb"], r["training_peak_mb"], r["train_samples_per_s"]])
    headers = ["case", "cloud pts", *[f"{s} ms" for s in STAGES], "total ms", "MB before", "peak MB predict", "peak MB +train", "train samples/s"]
    print(f"device {args.device}, {rows and r['threads']} torch threads, medians of {args.repeats} predictions, untrained weights")
    print(tabulate(rows, headers, floatfmt=("", "", ".1f", ".1f", ".1f", ".1f", ".1f", ".0f", ".0f", ".0f", ".3f")))


if __name__ == "__main__":
    main()
