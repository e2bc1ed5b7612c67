"""Command-line options made from config dataclasses, so a dataclass is the one place an option is
declared: its fields become `--field-name` options, its docstring gives their help.

Help convention: the class docstring describes each field on a line `name: text` (continuation lines
indented further). Every generated option defaults to None ("not given"), so the dataclass keeps its
own defaults and `i2pbench.config.from_mapping` checks the values given (strict keys, types, ranges).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from pathlib import Path
from collections.abc import Callable
from typing import Any

import typer

_FIELD_LINE = re.compile(r"^(\s*)([a-z_][a-z0-9_]*): (.*)$")


def field_help(cls: type) -> dict[str, str]:
    """Field name -> help text, from `name: text` lines of the class docstring (indented lines continue)."""
    out: dict[str, str] = {}
    current, indent = None, 0
    for line in inspect.cleandoc(cls.__doc__ or "").splitlines():
        match = _FIELD_LINE.match(line)
        depth = len(line) - len(line.lstrip())
        if match and (current is None or depth <= indent):
            current, indent = match.group(2), depth
            out[current] = match.group(3).strip()
        elif current and line.strip() and depth > indent:
            out[current] += " " + line.strip()
        else:
            current = None
    return out


def _option_type(annotation: Any) -> tuple[type, str]:
    """(the type typer parses a field as, a note on its values) for a field's type hint: Optional[X] is X,
    a Literal is a string whose choices the note lists (the dataclass checks them)."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _option_type(options[0]) if len(options) == 1 else (str, "")
    if origin is typing.Literal:
        return str, "one of " + ", ".join(str(v) for v in typing.get_args(annotation))
    if annotation in (bool, int, float, str, Path):
        return annotation, ""
    return str, ""


def _default_text(field: dataclasses.Field) -> str:
    if field.default is dataclasses.MISSING:
        return ""
    if isinstance(field.default, bool):
        return str(field.default).lower()
    return "none" if field.default is None else str(field.default)


def dataclass_parameters(cls: type, exclude: tuple[str, ...] = ()) -> list[inspect.Parameter]:
    """One keyword parameter per init field of dataclass `cls` (except `exclude`), each a typer option
    `--name` (`--name/--no-name` for booleans) defaulting to None, its help from the docstring with the
    dataclass default; for `command_from_parameters`."""
    helps = field_help(cls)
    hints = typing.get_type_hints(cls)
    parameters = []
    for field in dataclasses.fields(cls):
        if not field.init or field.name in exclude:
            continue
        type_, note = _option_type(hints[field.name])
        flag = "--" + field.name.replace("_", "-")
        decls = [f"{flag}/--no-{flag[2:]}"] if type_ is bool else [flag]
        default = _default_text(field)
        text = " ".join(t for t in (helps.get(field.name, ""), f"({note})" if note else "", f"(default {default})" if default else "") if t)
        option = typer.Option(None, *decls, help=text, show_default=False)
        parameters.append(inspect.Parameter(field.name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=type_ | None))
    return parameters


def command_from_parameters(function: Callable[..., Any], parameters: list[inspect.Parameter], name: str) -> Callable[..., Any]:
    """A typer command that calls `function(**values)` and whose options are `parameters`."""

    def command(**values: Any) -> Any:
        return function(**values)

    command.__signature__ = inspect.Signature(parameters)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in parameters}
    command.__name__ = command.__qualname__ = name.replace("-", "_")
    return command


def given(values: dict[str, Any], cls: type) -> dict[str, Any]:
    """The values of `cls`'s fields that were given on the command line (not None)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in values.items() if k in names and v is not None}
