"""3D segments with and without the image's own 2D labels (`prepare --seg3d-own-frame`): mean best IoU
of the GT edges, cloud rows and bytes stored, and prepare time, on synthetic 7-Scenes, for the oracle
(object ids) and a classical segmenter, at stride 1 (every frame an image: `other-half` voting, two seg3d
per fragment) and stride 2 (`unpaired` voting, one seg3d per fragment). Run:
    .venv/bin/python bench/bench_seg3d.py [--frames 20] [--fragment-frames 10] [--segmenters oracle,slic]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from tabulate import tabulate
from threadpoolctl import threadpool_limits

from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.reader import read_samples
from i2pbench.segment import annotator_factory
from i2pbench.segment.stats import segment_stats
from i2pbench.store import read_manifest


def run(raw: Path, out: Path, segmenter: str, stride: int, fragment_frames: int, own_frame: bool) -> dict:
    config = PrepareConfig(fragment_frames=fragment_frames, stride=stride, segmenter=segmenter, seg3d_own_frame=own_frame)
    start = time.perf_counter()
    prepare(CONVERTERS.get("7scenes")(raw), out, config, progress=False, annotator=annotator_factory(segmenter))
    seconds = time.perf_counter() - start
    samples = read_samples(out)
    stats = [segment_stats(s) for s in samples]
    entries = read_manifest(out / "7scenes")["scenes"].values()
    cloud_bytes = sum(p.stat().st_size for p in out.rglob("clouds-*.parquet"))
    return {
        "samples": len(samples),
        "mean best IoU (3D)": float(np.mean([s["mean_best_iou"] for s in stats])),
        "mean best IoU (2D)": float(np.mean([s["mean_best_iou_2d"] for s in stats])),
        "cloud rows": sum(e["n_clouds"] for e in entries),
        "cloud MB": cloud_bytes / 1e6,
        "s": seconds,
        "voting": sorted({s.source["segments"]["seg3d_voting"] for s in samples}),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--fragment-frames", type=int, default=10)
    parser.add_argument("--segmenters", default="oracle,slic")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    from i2pbench import synth

    rows = []
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(1):
        raw = Path(tmp) / "raw"
        synth.synthesize(raw, "7scenes", scenes=1, frames=args.frames, seed=args.seed)
        for segmenter in args.segmenters.split(","):
            for stride in (1, 2):
                for own in (True, False):
                    result = run(raw, Path(tmp) / f"{segmenter}-{stride}-{own}", segmenter, stride, args.fragment_frames, own)
                    rows.append([segmenter, stride, "included" if own else "excluded", *result.values()])
    headers = ["segmenter", "stride", "own frame", "samples", "mean best IoU (3D)", "mean best IoU (2D)", "cloud rows", "cloud MB", "prepare s", "voting"]
    print(tabulate(rows, headers=headers, floatfmt=".3f"))


if __name__ == "__main__":
    main()
