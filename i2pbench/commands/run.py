"""`i2pbench run --protocol P --methods a,b --data DATA --out RUN` (or `--test DATASET/SCENE` instead of
--protocol: the generic protocol): the benchmark matrix."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer

PROTOCOL_HELP = "A shipped protocol (docs/protocols.md: demo, cross-dataset, ...) or a TOML file; none: --test."
TEST_HELP = "No protocol: test DATASET/SCENE, or all of DATASET (repeatable; default: all data)."
METHODS_HELP = "Method rows: NAME, a [variants] label or LABEL=METHOD{key = value}, comma-separated."
EXECUTOR_HELP = "local (this process), process (--workers processes) or ray (Ray tasks)."


def parse_noise(text: str, option: str) -> tuple[float, float]:
    """'ROT,TRANS' (degrees, metres) as two floats."""
    try:
        rot, trans = (float(x) for x in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"expected ROT_DEG,TRANS_M, got {text!r}", param_hint=option) from None
    return rot, trans


def parse_sweep(text: str) -> list[tuple[float, float]]:
    """'R,T;R,T;...' as a list of levels ('' or 'none' = no sweep)."""
    if text.strip().lower() in ("", "none"):
        return []
    return [parse_noise(level, "--prior-sweep") for level in text.split(";") if level.strip()]


def load_run_inputs(protocol: Optional[str], tests: Optional[list[str]], data: dict[str, Path], methods: str, sets: list[str] | None, max_samples: Optional[int] = None,
                    prior_noise: Optional[str] = None, prior_sweep: Optional[str] = None, rr_threshold: Optional[float] = None) -> tuple[Any, list, dict]:
    """The protocol (a shipped or user file, or the generic one of `--test` over the default data) with
    the CLI overrides applied, the method rows and the per-row config overrides."""
    import dataclasses

    from ..config import parse_assignments
    from ..errors import ConfigError
    from ..generic_protocol import generic_protocol
    from ..protocol import PriorNoise, load_protocol
    from ..runplan import DEFAULT_DATA, parse_method_rows

    if protocol is not None and tests:
        raise ConfigError("--test builds the generic protocol: give --protocol or --test, not both")
    if protocol is None and DEFAULT_DATA not in data:
        raise ConfigError("without --protocol, the generic protocol tests the unnamed --data root: give one")
    proto = load_protocol(protocol) if protocol is not None else generic_protocol(data[DEFAULT_DATA], [t for value in tests or [] for t in value.split(",") if t.strip()])
    try:
        noise = PriorNoise(*parse_noise(prior_noise, "--prior-noise")) if prior_noise is not None else None
    except ValueError as exc:
        raise ConfigError(f"--prior-noise: {exc}") from None
    sweep = parse_sweep(prior_sweep) if prior_sweep is not None else None
    if max_samples is not None and max_samples < 1:
        raise ConfigError("--max-samples must be at least 1")
    proto = proto.with_options(prior=noise, sweep=sweep, max_per_scene=max_samples)
    if rr_threshold is not None:
        try:
            proto = dataclasses.replace(proto, evaluation=dataclasses.replace(proto.evaluation, rr_threshold=rr_threshold))
        except ValueError as exc:
            raise ConfigError(f"--rr-threshold: {exc}") from None
    return proto, parse_method_rows(methods), parse_assignments(sets or [])


DATA_HELP = "Data root, or a data variant NAME=ROOT for the cells that name one (repeatable)."


def parse_data(values: list[str]) -> dict[str, Path]:
    """`--data` values as data variants by name (an unnamed root is `default`)."""
    from ..errors import ConfigError
    from ..runplan import DEFAULT_DATA

    roots: dict[str, Path] = {}
    for value in values:
        name, sep, root = value.partition("=")
        name, root = (name, root) if sep and not Path(value).exists() else (DEFAULT_DATA, value)
        if name in roots:
            raise ConfigError(f"--data: two roots for the data variant '{name}'")
        roots[name] = Path(root)
    return roots


def executor_config(executor: str, workers: int, address: Optional[str]):
    """The ExecutorConfig of the options (ConfigError naming a bad value)."""
    from ..config import from_mapping
    from ..executor import ExecutorConfig

    return from_mapping(ExecutorConfig, {"executor": executor, "workers": workers, "address": address}, "executor options")


def print_summary(summary: dict[str, Any]) -> None:
    """One row per method row and cell (means over the cell's test scenes), then failures and leak flags."""
    from tabulate import tabulate

    from ..summary import format_cell as _fmt

    rows = []
    for method, entry in summary["methods"].items():
        name = method + (" (GT oracle)" if entry["uses_ground_truth"] else "") + (" (RGB-D)" if "depth" in entry["inputs"] else "")
        for cell, block in entry["cells"].items():
            o = block["overall"]
            runtime = block["runtime"].get("runtime_s")
            rows.append([name, cell, o.get("n_samples"), o.get("n_failed"), _fmt(o.get("IR")), _fmt(o.get("IR_px")), _fmt(o.get("RR")), _fmt(o.get("RMSE")), _fmt(o.get("RRE")), _fmt(o.get("RTE")), _fmt(None if runtime is None else 1000 * runtime, 2)])
    headers = ["method", "cell", "n", "failed", "IR", "IR_px", "RR", "RMSE (m)", "RRE (deg)", "RTE (m)", "ms/sample"]
    typer.echo(tabulate(rows, headers=headers, tablefmt="simple", disable_numparse=True))
    failures = summary["failures"]
    if failures["count"]:
        typer.secho(f"{failures['count']} sample(s) got no answer from a method (recorded as failed registrations):", fg="yellow")
        for method, cells in failures["by_method_cell"].items():
            for cell, count in cells.items():
                typer.echo(f"  {method} / {cell}: {count}")
        for entry in failures["listed"][:5]:
            typer.echo(f"  {entry['method']} {entry['sample_id']}: {entry['status']}: {entry['message']}")
    for reason in summary["leak_reasons"]:
        typer.secho(f"LEAKING PROTOCOL: {reason}", fg="red", bold=True)
    for warning in summary["warnings"]:
        typer.secho(f"warning: {warning}", fg="yellow")
    for lost in summary["protocol"]["missing_tests"]:
        typer.secho(f"warning: cell {lost['cell']}: no {lost['dataset']}/{lost['scene']} samples of split(s) {lost['splits']} in the data", fg="yellow")


def main(
    protocol: Optional[str] = typer.Option(None, "--protocol", help=PROTOCOL_HELP),
    test: Optional[list[str]] = typer.Option(None, "--test", help=TEST_HELP),
    methods: str = typer.Option(..., "--methods", help=METHODS_HELP),
    data: list[str] = typer.Option(..., "--data", help=DATA_HELP),
    out: Path = typer.Option(..., "--out", help="The RUN folder (created; a rerun resumes it)."),
    executor: str = typer.Option("local", "--executor", help=EXECUTOR_HELP),
    workers: int = typer.Option(1, "--workers", help="Worker processes, or CPUs of a private local Ray."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster to join (outputs on a shared file system)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace results of another configuration (unchanged jobs are kept)."),
    max_samples: Optional[int] = typer.Option(None, "--max-samples", help="At most this many samples per test scene (evenly spaced)."),
    prior_noise: Optional[str] = typer.Option(None, "--prior-noise", help="Main pose-prior noise ROT_DEG,TRANS_M, e.g. 10,0.2."),
    prior_sweep: Optional[str] = typer.Option(None, "--prior-sweep", help="Prior sweep levels 'R,T;R,T;...' ('none': no sweep)."),
    rr_threshold: Optional[float] = typer.Option(None, "--rr-threshold", help="RR threshold in metres of RMSE (generic protocol: 0.05)."),
    set_: Optional[list[str]] = typer.Option(None, "--set", help="A row's config value LABEL.KEY=VALUE (TOML; repeatable)."),
    device: str = typer.Option("cpu", "--device", help="Torch device of the learned methods (cpu, cuda, cuda:1)."),
    models: Optional[Path] = typer.Option(None, "--models", help="Model store shared across runs (default RUN/models)."),
    in_process: bool = typer.Option(False, "--in-process", help="Debugging: methods in this process, not isolated (marked)."),
    no_sandbox: bool = typer.Option(False, "--no-sandbox", help="Debugging: isolated workers without the Landlock sandbox (marked process-only)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Benchmark methods under a protocol or on any data (--test).

    The matrix is method row x cell x test scene x prior level: train where a method needs it, predict
    (each job's raw answers stored), then score. Without --protocol the generic protocol runs: one cell
    per tested dataset, trained on its train split, prior --prior-noise (default 10 deg, 0.2 m). Writes RUN/results.parquet (one
    row per sample), RUN/summary.json (per method row and cell) and RUN/config.json; finished jobs are
    skipped on a rerun, and a changed evaluation setting only re-scores."""
    from ..runner import run_benchmark

    roots = parse_data(data)
    proto, rows, overrides = load_run_inputs(protocol, test, roots, methods, set_, max_samples, prior_noise, prior_sweep, rr_threshold)
    result = run_benchmark(proto, roots, out, rows, overrides, executor=executor_config(executor, workers, address), overwrite=overwrite, device=device, progress=progress, models=models, isolated=not in_process, sandboxed=not no_sandbox)
    print_summary(result.summary)
    for model, message in result.fits_failed.items():
        typer.secho(f"training failed ({model}): {message}", fg="red")
    typer.echo(f"jobs: {result.jobs_run} run, {result.jobs_skipped} already done; models: {result.fits_run} trained, {result.fits_skipped} reused")
    typer.echo(f"wrote {out / 'results.parquet'}, {out / 'summary.json'} and {out / 'config.json'}")
