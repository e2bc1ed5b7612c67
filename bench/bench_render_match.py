"""Benchmark of `render-match` variants side by side: SIFT / ORB and 1 / 2 / 3 render-match rounds, with
identity-prior as the floor, on prepared data (default: the demo's data, `i2pbench demo --out runs/demo`).

Run: .venv/bin/python bench/bench_render_match.py [--data runs/demo/data] [--prior 5,0.1] [--max-samples 12]
Per variant: IR (5 cm), RR (RMSE < 5 cm), median RTE / RRE over all samples, correspondences and ms
per sample, and the time ratio to the default (SIFT, 2 rounds).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from tabulate import tabulate

from i2pbench.protocol import PriorNoise, load_protocol
from i2pbench.runner import run_benchmark

VARIANTS = {
    "sift, 1 round": {"features": "sift", "iterations": 1},
    "sift, 2 rounds (default)": {"features": "sift", "iterations": 2},
    "sift, 3 rounds": {"features": "sift", "iterations": 3},
    "orb, 1 round": {"features": "orb", "iterations": 1},
    "orb, 2 rounds": {"features": "orb", "iterations": 2},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("runs/demo/data"))
    parser.add_argument("--prior", default="5,0.1", help="rotation degrees, translation metres")
    parser.add_argument("--max-samples", type=int, default=12, help="per test scene (0 = all)")
    args = parser.parse_args()
    rotation, translation = (float(v) for v in args.prior.split(","))
    protocol = load_protocol("demo").with_options(prior=PriorNoise(rotation, translation), sweep=[], max_per_scene=args.max_samples)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        floor = run_benchmark(protocol, args.data, Path(tmp) / "floor", ["identity-prior"]).results
        rows.append(["identity-prior", None, floor["RR"].mean(), floor["RTE"].median(), floor["RRE"].median(), 0, floor["runtime_s"].mean() * 1000])
        for k, (label, config) in enumerate(VARIANTS.items()):
            res = run_benchmark(protocol, args.data, Path(tmp) / f"v{k}", ["render-match"], {"render-match": config}).results
            rows.append([label, res["IR"].mean(), res["RR"].mean(), res["RTE"].median(), res["RRE"].median(), res["n_corr"].mean(), res["runtime_s"].mean() * 1000])
    default_ms = next(r[6] for r in rows if "default" in r[0])
    table = [r + [r[6] / default_ms] for r in rows]
    headers = ["variant", "IR", "RR", "RTE med (m)", "RRE med (deg)", "corr", "ms/sample", "time / default"]
    print(f"prior {rotation} deg / {translation} m, {len(floor)} samples from {args.data}")
    print(tabulate(table, headers, floatfmt=".3f", missingval="-"))


if __name__ == "__main__":
    main()
