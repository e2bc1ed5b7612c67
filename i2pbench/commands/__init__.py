"""Command-line commands: one module per `i2pbench` command, each with a `main` (or, for `prepare`, a
click group), all run through `domain_errors`."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import typer

from ..errors import I2PBenchError


def domain_errors(function: Callable[..., Any]) -> Callable[..., Any]:
    """`function` with its domain errors (`I2PBenchError`: bad input) turned into one red line on stderr
    and the error's exit code; any other exception is a bug and keeps its traceback."""

    @functools.wraps(function)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        try:
            return function(*args, **kwargs)
        except I2PBenchError as exc:
            typer.secho(f"error: {exc}", fg="red", err=True)
            raise typer.Exit(exc.exit_code) from None

    return wrapped
