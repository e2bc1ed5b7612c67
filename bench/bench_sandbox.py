"""The cost of the method workers' sandbox (`i2pbench.sandbox`), measured side by side in one process:
the demo's run matrix (bench_run's methods on its synthetic data) with Landlock-confined workers
(`landlock`), with isolated workers without the sandbox (`process-only`, `sandboxed=False`) and with
methods in the runner's process (`in-process`). Each level runs `--repeats` times, interleaved, torch on
one thread; the table shows the median, jobs/s and the ratio to process-only (the aim: under 1.02).
    .venv/bin/python bench/bench_sandbox.py [--scenes 2] [--frames 24] [--repeats 3] [--work /tmp/i2p-bench-sandbox]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
from pathlib import Path

os.environ["OMP_NUM_THREADS"] = "1"  # before torch: the workers' zygote inherits it

from tabulate import tabulate

from bench_run import METHODS, timed
from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.landlock import landlock_abi
from i2pbench.protocol import load_protocol
from i2pbench.runner import run_benchmark
from i2pbench.synth import synthesize

LEVELS = {"landlock": {}, "process-only": {"sandboxed": False}, "in-process": {"isolated": False}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--work", type=Path, default=Path("/tmp/i2p-bench-sandbox"))
    args = parser.parse_args()
    if landlock_abi() < 1:
        raise SystemExit("this kernel has no Landlock: there is no sandbox to measure")
    shutil.rmtree(args.work, ignore_errors=True)
    synthesize(args.work / "raw", "7scenes", args.scenes, args.frames, seed=0)
    data = args.work / "data"
    prepare(CONVERTERS.get("7scenes")(args.work / "raw"), data, PrepareConfig(fragment_frames=12, stride=2), progress=False)
    protocol = load_protocol("demo")
    seconds: dict[str, list[float]] = {level: [] for level in LEVELS}
    n_jobs = 0
    for repeat in range(args.repeats):
        for level, options in LEVELS.items():
            spent, result = timed(lambda: run_benchmark(protocol, data, args.work / f"run-{level}-{repeat}", METHODS, **options))
            seconds[level].append(spent)
            n_jobs = result.jobs_run
            assert set(result.results["sandbox"]) <= {level, "in-process"}  # the oracle runs in-process at every level
    med = {level: statistics.median(v) for level, v in seconds.items()}
    rows = [[level, f"{med[level]:.1f} s", f"{n_jobs / med[level]:.2f} jobs/s", f"{med[level] / med['process-only']:.3f}"] for level in LEVELS]
    print(f"{n_jobs} jobs ({', '.join(METHODS)}, demo protocol), Landlock ABI {landlock_abi()}; median of {args.repeats}, interleaved")
    print(tabulate(rows, headers=["sandbox level", "run matrix", "rate", "time / process-only"]))
    print("all runs:", {level: [round(s, 1) for s in v] for level, v in seconds.items()})
    shutil.rmtree(args.work, ignore_errors=True)


if __name__ == "__main__":
    main()
