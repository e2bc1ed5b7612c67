"""The `i2pbench` command line: one sub-command per module in `i2pbench/commands/`, listed in the order
of the workflow (raw data -> samples -> checks -> segments -> benchmark -> report).

Every command runs through `commands.domain_errors`: an `I2PBenchError` (bad input: a file, a setting,
a name) is printed as one red line and exits with its `exit_code`; anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import typer
from typer.core import TyperGroup

from .commands import demo, domain_errors, download, evaluate, inspect_cmd, migrate, prepare, report, run, score, segment, show, synth, train, validate


class Commands(TyperGroup):
    """The commands in workflow order rather than alphabetically."""

    ORDER = ("download", "synth", "prepare", "validate", "migrate", "inspect", "show", "segment", "train", "run", "score", "evaluate", "report", "demo")

    def list_commands(self, ctx) -> list[str]:
        return list(self.ORDER)


app = typer.Typer(
    name="i2pbench",
    cls=Commands,
    help="Prepare, validate and benchmark image-to-point-cloud (I2P) registration datasets and methods.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for _name, _module in (
    ("download", download), ("synth", synth), ("validate", validate), ("migrate", migrate), ("inspect", inspect_cmd), ("show", show),
    ("segment", segment), ("train", train), ("run", run), ("score", score), ("evaluate", evaluate), ("report", report), ("demo", demo),
):  # fmt: skip
    app.command(_name)(domain_errors(_module.main))
app.add_typer(prepare.app, name="prepare")


if __name__ == "__main__":
    app()
