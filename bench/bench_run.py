"""The benchmark matrix's own costs, measured side by side in one process (these machines are noisy):

1. the demo's run matrix on the `local`, `process` and `ray` executors (2 workers), jobs/s;
2. `prepare` of the demo's raw data on the three executors (2 workers), frames/s;
3. re-scoring a finished RUN with another RR threshold against running it (the aim: >= 20x faster);
4. isolation: the same matrix with isolated method workers against in-process methods, jobs/s and the
   per-sample transfer time of the isolated workers (the aim: at most 10 % slower).
Each configuration runs `--repeats` times, interleaved; the table shows the median and the ratios.
    .venv/bin/python bench/bench_run.py [--scenes 2] [--frames 24] [--repeats 2] [--work /tmp/i2p-bench-run]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import time
from pathlib import Path

from tabulate import tabulate

from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.evaluate import EvalConfig
from i2pbench.executor import ExecutorConfig
from i2pbench.protocol import load_protocol
from i2pbench.runfiles import RunFiles
from i2pbench.runner import run_benchmark, score_run
from i2pbench.synth import synthesize

METHODS = ["identity-prior", "oracle", "render-match"]


def timed(action) -> tuple[float, object]:
    start = time.perf_counter()
    value = action()
    return time.perf_counter() - start, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--work", type=Path, default=Path("/tmp/i2p-bench-run"))
    args = parser.parse_args()
    shutil.rmtree(args.work, ignore_errors=True)
    raw = args.work / "raw"
    synthesize(raw, "7scenes", args.scenes, args.frames, seed=0)
    config = PrepareConfig(fragment_frames=12, stride=2)
    executors = {kind: ExecutorConfig(kind, 1 if kind == "local" else 2) for kind in ("local", "process", "ray")}
    frames = sum(1 for _ in raw.glob("*/seq-*/frame-*.pose.txt"))
    protocol = load_protocol("demo")

    prepare_s: dict[str, list[float]] = {k: [] for k in executors}
    run_s: dict[str, list[float]] = {k: [] for k in [*executors, "in-process"]}
    rescore_s: list[float] = []
    transfer_ms: list[float] = []
    n_jobs = 0
    for repeat in range(args.repeats):
        for kind, executor in executors.items():
            out = args.work / f"data-{kind}-{repeat}"
            seconds, _ = timed(lambda: prepare(CONVERTERS.get("7scenes")(raw), out, config, progress=False, executor=executor))
            prepare_s[kind].append(seconds)
        data = args.work / "data-local-0"
        for kind in [*executors, "in-process"]:
            executor = executors.get(kind, executors["local"])
            run_dir = args.work / f"run-{kind}-{repeat}"
            seconds, result = timed(lambda: run_benchmark(protocol, data, run_dir, METHODS, executor=executor, isolated=kind != "in-process"))
            run_s[kind].append(seconds)
            n_jobs = result.jobs_run
            if kind == "local":
                rows = result.results
                transfer_ms.append(1000 * float(rows["time_transfer_s"].dropna().mean()))
                seconds, _ = timed(lambda: score_run(RunFiles(run_dir.resolve()), EvalConfig.from_dict({**protocol.evaluation.to_dict(), "rr_threshold": 0.1})))
                rescore_s.append(seconds)

    med = {k: statistics.median(v) for k, v in run_s.items()}
    rows = [[f"run matrix, {kind}", f"{med[kind]:.1f} s", f"{n_jobs / med[kind]:.2f} jobs/s", f"{med['local'] / med[kind]:.2f}x local"] for kind in executors]
    rows.append(["run matrix, in-process (not isolated)", f"{med['in-process']:.1f} s", f"{n_jobs / med['in-process']:.2f} jobs/s", f"isolated/in-process time {med['local'] / med['in-process']:.2f}"])
    pmed = {k: statistics.median(v) for k, v in prepare_s.items()}
    rows += [[f"prepare, {kind}", f"{pmed[kind]:.1f} s", f"{frames / pmed[kind]:.1f} frames/s", f"{pmed['local'] / pmed[kind]:.2f}x local"] for kind in executors]
    rescore = statistics.median(rescore_s)
    rows.append(["re-score (another RR threshold) vs run", f"{rescore:.2f} s", "", f"{med['local'] / rescore:.1f}x faster"])
    rows.append(["isolated transfer per sample", f"{statistics.median(transfer_ms):.2f} ms", "", ""])
    print(f"{n_jobs} jobs ({', '.join(METHODS)}, demo protocol: {len(protocol.prior.levels)} prior levels), {frames} raw frames; median of {args.repeats}")
    print(tabulate(rows, headers=["measure", "time", "rate", "ratio"]))
    shutil.rmtree(args.work, ignore_errors=True)


if __name__ == "__main__":
    main()
