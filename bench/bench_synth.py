"""Speed of `i2pbench synth` per layout: frames per second, the share of time spent inside Open3D's
ray caster (the rest is textures, shading, PNG/JPEG encoding and writing), and 1 vs 2 worker processes.

Run:
    .venv/bin/python bench/bench_synth.py [--scenes 2] [--frames 30] [--layouts 7scenes,tum,rgbdv2,scannet,kitti]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from tabulate import tabulate

from i2pbench.executor import ExecutorConfig
from i2pbench.synth import SynthConfig, synthesize
from i2pbench.synth.scene import SynthScene


def timed_cast(counter: dict):
    """Wrap SynthScene.cast to accumulate its wall time in counter['cast']."""
    original = SynthScene.cast

    def cast(self, origins, directions):
        start = time.perf_counter()
        try:
            return original(self, origins, directions)
        finally:
            counter["cast"] += time.perf_counter() - start

    return original, cast


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--layouts", default="7scenes,tum,rgbdv2,scannet,kitti")
    args = parser.parse_args()
    config = SynthConfig()
    rows = []
    for layout in args.layouts.split(","):
        counter = {"cast": 0.0}
        original, wrapped = timed_cast(counter)
        SynthScene.cast = wrapped
        try:
            with tempfile.TemporaryDirectory() as tmp:
                wall, cpu = time.perf_counter(), time.process_time()
                summary = synthesize(Path(tmp) / layout, layout, args.scenes, args.frames, 0, config)
                wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        finally:
            SynthScene.cast = original
        with tempfile.TemporaryDirectory() as tmp:
            wall2 = time.perf_counter()
            synthesize(Path(tmp) / layout, layout, args.scenes, args.frames, 0, config, executor=ExecutorConfig("process", 2))
            wall2 = time.perf_counter() - wall2
        frames = args.scenes * args.frames * (config.sequences_per_scene if layout == "7scenes" else 1)
        rows.append([layout, frames, summary.files, f"{wall:.1f}", f"{cpu:.1f}", f"{frames / wall:.1f}", f"{counter['cast'] / wall:.0%}",
                     f"{wall2:.1f}", f"{wall / wall2:.2f}x"])
    headers = ["layout", "frames", "files", "wall s", "CPU s", "frames/s", "ray casting share", "wall s (2 workers)", "speed-up"]
    print(tabulate(rows, headers=headers))


if __name__ == "__main__":
    main()
