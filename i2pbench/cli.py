"""The `i2pbench` command line: one sub-command per module in `i2pbench/commands/`, listed in the order
of the workflow (raw data -> samples -> checks -> segments -> benchmark -> report)."""

from __future__ import annotations

import typer

from .commands import demo, evaluate, inspect_cmd, migrate, prepare, report, run, segment, show, synth, train, validate

app = typer.Typer(
    name="i2pbench",
    help="Prepare, validate and benchmark image-to-point-cloud (I2P) registration datasets and methods.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

app.command("synth")(synth.main)
app.command("prepare")(prepare.main)
app.command("validate")(validate.main)
app.command("migrate")(migrate.main)
app.command("inspect")(inspect_cmd.main)
app.command("show")(show.main)
app.command("segment")(segment.main)
app.command("train")(train.main)
app.command("run")(run.main)
app.command("evaluate")(evaluate.main)
app.command("report")(report.main)
app.command("demo")(demo.main)


if __name__ == "__main__":
    app()
