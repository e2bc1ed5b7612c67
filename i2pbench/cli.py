"""The `i2pbench` command line: one sub-command per module in `i2pbench/commands/`."""

from __future__ import annotations

import typer

from .commands import inspect_cmd, show, validate
from .commands import evaluate
from .commands import report
from .commands import demo
from .commands import prepare
from .commands import run, train
from .commands import synth
from .commands import segment

app = typer.Typer(
    name="i2pbench",
    help="Prepare, validate and benchmark image-to-point-cloud (I2P) registration datasets and methods.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

app.command("validate")(validate.main)
app.command("inspect")(inspect_cmd.main)
app.command("show")(show.main)
app.command("evaluate")(evaluate.main)
app.command("report")(report.main)
app.command("demo")(demo.main)
app.command("prepare")(prepare.main)
app.command("run")(run.main)
app.command("train")(train.main)
app.command("synth")(synth.main)
app.command("segment")(segment.main)


if __name__ == "__main__":
    app()
