"""`i2pbench prepare DATASET --raw ROOT --out DATA [options]`: convert a raw dataset into I2P samples.

One sub-command per dataset converter (`i2pbench.plugins.CONVERTERS`), built when asked for: its options
are the fields of `PrepareConfig` (shared by every dataset), of `ExecutorConfig` and of the converter's own
`Options` dataclass, with the help their docstrings give (`i2pbench.cli_options`). Nothing here is per
dataset.
"""

from __future__ import annotations

import inspect
import logging
from pathlib import Path
from typing import Any, Optional

import typer
from typer.core import TyperCommand, TyperGroup

from ..cli_options import command_from_parameters, dataclass_parameters, given
from ..plugin_index import summary_of
from . import domain_errors


def _common(raw: Path = typer.Option(..., "--raw", help="Root of the raw dataset in its native layout."),
            out: Path = typer.Option(..., "--out", help="Data root; samples go to `OUT/<dataset>/<scene>/part-*.parquet`."),
            scenes: Optional[str] = typer.Option(None, "--scenes", help="Comma-separated scenes to convert (default: every scene found)."),
            overwrite: bool = typer.Option(False, "--overwrite", help="Redo scenes already prepared (and allow changed parameters)."),
            quiet: bool = typer.Option(False, "--quiet", help="No progress bars.")) -> None:  # fmt: skip
    """The options every dataset shares besides the config dataclasses (only its signature is used)."""


def dataset_command(name: str) -> typer.Typer:
    """A one-command typer app `name` whose options come from the dataclasses (see the module docstring)."""
    from ..convert import CONVERTERS, PrepareConfig
    from ..executor import ExecutorConfig

    converter = CONVERTERS.get(name)
    shared = [*inspect.signature(_common, eval_str=True).parameters.values(), *dataclass_parameters(PrepareConfig), *dataclass_parameters(ExecutorConfig)]
    shared = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in shared]
    own = dataclass_parameters(converter.Options)
    clash = sorted({p.name for p in own} & {p.name for p in shared})
    if clash:
        raise typer.BadParameter(f"dataset {name}: option(s) {clash} of {converter.Options.__name__} clash with prepare's own options")
    summary = summary_of(inspect.getdoc(inspect.getmodule(converter))) or name
    app = typer.Typer(add_completion=False, rich_markup_mode="markdown")
    app.command(
        name,
        help=f"{summary}\n\nConvert a raw {name} dataset into I2P samples: images at the stored size with registered depth, clouds fused "
        "from fragments (or single frames), voxel-downsampled with colour, GT pose, split and overlap. Bad frames are skipped, logged "
        "and counted in the manifest; finished scenes are reused on a rerun.",
        short_help=summary,
    )(command_from_parameters(domain_errors(lambda **values: run_prepare(name, values)), shared + own, name))
    return app


class PrepareGroup(TyperGroup):
    """`prepare`: a sub-command per registered dataset converter. Its help lists them from the registry's
    listing (names and summaries read from the sources, no converter imported); a dataset's own command,
    whose options come from its converter, is built when it is run or its help is asked for."""

    listed: dict[str, str] | None = None  # name -> summary while the group's help lists the commands

    def list_commands(self, ctx) -> list[str]:
        from ..plugins import CONVERTERS

        return list(self.listed or CONVERTERS.listing())

    def format_help(self, ctx, formatter) -> None:
        from ..plugins import CONVERTERS

        self.listed = CONVERTERS.listing()
        try:
            super().format_help(ctx, formatter)
        finally:
            self.listed = None

    def get_command(self, ctx, name: str):
        from ..errors import PluginError
        from ..plugins import CONVERTERS

        if self.listed is not None:
            return TyperCommand(name, short_help=self.listed.get(name, ""))
        try:
            CONVERTERS.get(name)
        except PluginError as exc:
            raise typer.BadParameter(str(exc), param_hint="DATASET") from None
        return typer.main.get_command(dataset_command(name))


app = typer.Typer(cls=PrepareGroup, no_args_is_help=True, add_completion=False, rich_markup_mode="markdown")


@app.callback()
def main() -> None:
    """Convert a raw dataset into Parquet I2P samples.

    `i2pbench prepare DATASET --raw RAW --out DATA`, one sub-command per dataset; `prepare DATASET --help`
    lists the dataset's own options."""


def run_prepare(dataset: str, values: dict[str, Any]) -> None:
    """Build the converter and the configs from the parsed options, run `prepare`, print the summary."""
    from tabulate import tabulate

    from ..config import from_mapping
    from ..convert import CONVERTERS, PrepareConfig
    from ..convert.pipeline import parallelism, prepare
    from ..executor import ExecutorConfig
    from ..segment import annotator_factory

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    cls = CONVERTERS.get(dataset)
    config = PrepareConfig.from_dict(given(values, PrepareConfig))
    executor = from_mapping(ExecutorConfig, given(values, ExecutorConfig), "executor options")
    converter = cls(values["raw"], given(values, cls.Options))
    wanted = [s.strip() for s in values["scenes"].split(",") if s.strip()] if values["scenes"] else None
    summary = prepare(converter, values["out"], config, wanted, overwrite=values["overwrite"], progress=not values["quiet"], executor=executor, annotator=annotator_factory(config.segmenter))
    reasons = sorted(summary.skipped_total())
    rows = []
    for scene in summary.written:
        written, skipped = summary.written[scene], summary.skipped[scene]
        rows.append([scene, written["train"], written["val"], written["test"], *(skipped[r] for r in reasons)])
    if rows:
        typer.echo(tabulate(rows, headers=["scene", "train", "val", "test", *(f"skip:{r}" for r in reasons)]))
    if summary.reused:
        typer.echo(f"already prepared (use --overwrite to redo): {', '.join(summary.reused)}")
    if summary.tasks:
        ran, warning = parallelism(summary, executor)
        typer.echo(ran)
        if warning:
            typer.secho(f"warning: {warning}", fg="yellow")
    for where, why in summary.ignored.items():
        typer.secho(f"left out {where}: {why}", fg="yellow")
    if summary.mixed_parameters:
        typer.secho(f"scene(s) {', '.join(summary.mixed_parameters)} keep the parameters they were prepared with, not these "
                    "(each scene's are in the manifest; rerun them with --overwrite --scenes to make the dataset uniform)", fg="yellow")
    total = summary.skipped_total()
    typer.echo(f"{summary.n_samples} samples written to {summary.dataset_dir}; frames skipped: {sum(total.values())}" + (f" {dict(total)}" if total else ""))
