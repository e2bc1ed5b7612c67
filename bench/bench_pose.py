"""Benchmark of `estimate_pose`: the reference setting (P3P RANSAC, 50000 iterations, 8 px) against the
fast setting (USAC MAGSAC + LM refinement) on synthetic correspondences of known pose, side by side.

Run: .venv/bin/python bench/bench_pose.py [--n 5000] [--trials 10]
Per outlier share: median time of each setting, the time ratio reference/fast, and the share of trials
registered (rotation < 1 degree and translation < 5 cm).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial.transform import Rotation
from tabulate import tabulate

from i2pbench.geometry import invert, make_pose, project, transform
from i2pbench.metrics import rotation_error_deg, translation_error
from i2pbench.pose import estimate_pose

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def correspondences(n: int, outlier_share: float, rng: np.random.Generator):
    """n correspondences of a random pose: 1 px noise, `outlier_share` of them replaced by random pixels."""
    T = make_pose(Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix(), rng.uniform(-1, 1, 3))
    cam = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(1.5, 6, n)])
    pixels, _ = project(cam, K)
    pixels += rng.normal(0, 1.0, pixels.shape)
    bad = rng.random(n) < outlier_share
    pixels[bad] = rng.uniform([0, 0], [640, 480], (int(bad.sum()), 2))
    return pixels, transform(invert(T), cam), T


def run(setting: str, cases, seed: int = 0) -> tuple[float, float]:
    """(median seconds, share registered) of one setting over the cases."""
    times, ok = [], []
    for pixels, points, T in cases:
        start = time.perf_counter()
        result = estimate_pose(pixels, points, K, setting=setting, seed=seed)
        times.append(time.perf_counter() - start)
        ok.append(result.success and rotation_error_deg(T, result.T) < 1.0 and translation_error(T, result.T) < 0.05)
    return float(np.median(times)), float(np.mean(ok))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=5000, help="correspondences per trial")
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows = []
    for share in (0.2, 0.5, 0.8, 0.9):
        cases = [correspondences(args.n, share, rng) for _ in range(args.trials)]
        t_ref, ok_ref = run("reference", cases)
        t_fast, ok_fast = run("fast", cases)
        rows.append([f"{share:.0%}", f"{1e3 * t_ref:.1f}", f"{1e3 * t_fast:.1f}", f"{t_ref / t_fast:.2f}", f"{ok_ref:.2f}", f"{ok_fast:.2f}"])
    print(f"estimate_pose on {args.n} correspondences, {args.trials} trials per row (median times)")
    print(tabulate(rows, headers=["outliers", "reference ms", "fast ms", "ratio ref/fast", "reference registered", "fast registered"], disable_numparse=True))


if __name__ == "__main__":
    main()
