"""Training throughput of `matr`'s real loop (`methods/matr/train.py`, the one the pre-training recipe
runs) at the `small` preset: torch threads x DataLoader workers, side by side in interleaved rounds.

Each setting trains `--epochs` epochs on one synthetic room (`bench_matr.make_data`: two sequences of
`--frames` frames at 160x120) in its own spawned process; the figure is the best epoch's samples/s (the
loop's own per-epoch wall time, data pipeline included, no validation), with the CPU time of the process
and its DataLoader workers over the same run (cores used = CPU s / wall s: below the setting's count, the
machine did not give it those cores). The first row is the recipe's setting before DataLoader workers
(`--threads 1`, `num_workers 0`); ratios are against it. Run:
    .venv/bin/python bench/bench_train.py [--frames 24] [--epochs 2] [--rounds 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tabulate import tabulate

from bench_matr import make_data

SETTINGS = [(1, 0), (2, 0), (1, 1), (2, 1)]  # (torch threads, DataLoader workers); the first is the baseline


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its waited-for children (the DataLoader workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run_setting(args: tuple) -> dict:
    """Train `epochs` epochs with this setting in a fresh workdir; the best epoch's samples/s."""
    data, threads, workers, epochs = args
    import torch

    from i2pbench.methods.matr.checkpoint import read_log
    from i2pbench.methods.matr.config import MatrConfig
    from i2pbench.methods.matr.train import train
    from i2pbench.reader import SampleReader

    torch.set_num_threads(threads)
    samples = list(SampleReader(data))
    config = MatrConfig(preset="small", epochs=epochs, val_fraction=0.0, num_workers=workers)
    with tempfile.TemporaryDirectory() as workdir:
        cpu, wall = cpu_seconds(), time.perf_counter()
        train(config, samples, Path(workdir))
        cpu, wall = cpu_seconds() - cpu, time.perf_counter() - wall
        log = read_log(Path(workdir))
    best = min(log, key=lambda r: r["seconds"])
    return {"samples_per_s": best["train_samples"] / best["seconds"], "cores": cpu / wall, "samples": best["train_samples"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24, help="frames per sequence of the synthetic room")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    context = multiprocessing.get_context("spawn")
    best: dict[tuple[int, int], dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = make_data(Path(tmp), 160, 120, 6000, frames=args.frames)
        for _ in range(args.rounds):
            for threads, workers in SETTINGS:
                with ProcessPoolExecutor(1, mp_context=context) as pool:  # not daemonic: its DataLoader may start workers
                    r = pool.submit(run_setting, (data, threads, workers, args.epochs)).result()
                if (threads, workers) not in best or r["samples_per_s"] > best[threads, workers]["samples_per_s"]:
                    best[threads, workers] = r
    base = best[SETTINGS[0]]["samples_per_s"]
    rows = [[threads, workers, r["samples_per_s"], r["samples_per_s"] / base, r["cores"]] for (threads, workers), r in best.items()]
    print(f"matr preset small, {best[SETTINGS[0]]['samples']} training samples, best epoch of {args.epochs} over {args.rounds} round(s)")
    print(tabulate(rows, ["torch threads", "DataLoader workers", "samples/s", "x baseline", "cores used"], floatfmt=("", "", ".2f", ".2f", ".2f")))


if __name__ == "__main__":
    main()
