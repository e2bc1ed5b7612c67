"""The `i2pbench` command line: one sub-command per module in `i2pbench/commands/`, listed in help panels
in the order of the workflow (data -> benchmark -> output).

Every command runs through `commands.domain_errors`: an `I2PBenchError` (bad input: a file, a setting,
a name) is printed as one red line and exits with its `exit_code`; anything else is a bug and keeps its
traceback. The command modules import only typer and the standard library at their top (their heavy
modules inside the command), so `--help` answers at once; `tests/test_cli.py` bounds what this imports.
"""

from __future__ import annotations

import typer
from typer.core import TyperGroup

from .commands import demo, domain_errors, download, evaluate, inspect_cmd, migrate, prepare, report, run, score, segment, show, synth, train, validate

# help panel -> (command name, module) in workflow order; `prepare` is a group with a command per dataset
PANELS = {
    "Data": (("download", download), ("synth", synth), ("prepare", prepare), ("validate", validate), ("inspect", inspect_cmd),
             ("show", show), ("segment", segment), ("migrate", migrate)),
    "Benchmark": (("train", train), ("run", run), ("score", score), ("evaluate", evaluate)),
    "Output": (("report", report),),
    "Try it": (("demo", demo),),
}  # fmt: skip


class Commands(TyperGroup):
    """The commands in workflow order rather than alphabetically."""

    def list_commands(self, ctx) -> list[str]:
        return [name for commands in PANELS.values() for name, _ in commands]


app = typer.Typer(
    name="i2pbench",
    cls=Commands,
    help="Prepare, validate and benchmark image-to-point-cloud (I2P) registration datasets and methods.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",  # paragraphs re-flowed to the terminal; `code` (paths with <placeholders>) stays literal
)

for _panel, _commands in PANELS.items():
    for _name, _module in _commands:
        if _module is prepare:
            app.add_typer(prepare.app, name=_name, rich_help_panel=_panel)
        else:
            app.command(_name, rich_help_panel=_panel)(domain_errors(_module.main))


if __name__ == "__main__":
    app()
