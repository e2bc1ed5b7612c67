"""Strict dataclass configs: build a config from a mapping, rejecting unknown keys and wrong types.

Every error names where the mapping came from (a file, a method, a CLI option) and the key.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigError

import tomllib

C = TypeVar("C")


def check_choice(what: str, value: Any, choices: Any) -> None:
    """Raise ConfigError "`what` must be one of `choices`, got `value`" unless `value` is in `choices`."""
    if value not in choices:
        raise ConfigError(f"{what} must be one of {choices}, got {value!r}")


def _check_value(value: Any, annotation: Any, where: str, key: str) -> Any:
    """Check (and lightly coerce: int -> float, list -> tuple) the value of `key` against a type hint."""
    origin = typing.get_origin(annotation)
    if annotation is Any:
        return value
    if origin is typing.Literal:
        if value not in typing.get_args(annotation):
            raise ConfigError(f"{where}: key '{key}': expected one of {list(typing.get_args(annotation))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        options = [o for o in typing.get_args(annotation) if o is not type(None)]
        if value is None and len(options) < len(typing.get_args(annotation)):
            return None
        if len(options) == 1:
            return _check_value(value, options[0], where, key)
        for option in options:
            try:
                return _check_value(value, option, where, key)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: key '{key}': {value!r} fits none of {annotation}")
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: key '{key}': expected a list, got {value!r}")
        args = typing.get_args(annotation)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: key '{key}': expected {len(args)} values, got {len(value)}")
            return tuple(_check_value(v, a, where, f"{key}[{k}]") for k, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_check_value(v, item, where, f"{key}[{k}]") for k, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: key '{key}': expected a table, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(annotation):
        if isinstance(value, annotation):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: key '{key}': expected a table, got {value!r}")
        return from_mapping(annotation, value, where, prefix=f"{key}.")
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: key '{key}': expected a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: key '{key}': expected an integer, got {value!r}")
        return value
    if annotation is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"{where}: key '{key}': expected a path, got {value!r}")
        return Path(value)
    if isinstance(annotation, type) and not isinstance(value, annotation):
        raise ConfigError(f"{where}: key '{key}': expected {annotation.__name__}, got {value!r}")
    return value


def check_known_keys(cls: type, data: Mapping[str, Any], where: str, prefix: str = "") -> None:
    """Raise ConfigError naming `where` and every key of `data` that is not an init field of dataclass `cls`."""
    fields = sorted(f.name for f in dataclasses.fields(cls) if f.init)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        names = ", ".join(f"'{prefix}{k}'" for k in unknown)
        raise ConfigError(f"{where}: unknown key {names}; allowed here: {', '.join(fields)}")


def from_mapping(cls: type[C], data: Mapping[str, Any] | None, where: str, prefix: str = "") -> C:
    """An instance of dataclass `cls` from `data`; unknown keys, missing required keys and values of
    the wrong type or range raise ConfigError naming `where` and the key (nested keys as `a.b[2].c`)."""
    data = dict(data or {})
    check_known_keys(cls, data, where, prefix)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = typing.get_type_hints(cls)
    values = {}
    for name, f in fields.items():
        if name in data:
            values[name] = _check_value(data[name], hints[name], where, f"{prefix}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key '{prefix}{name}'")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        at = f" in '{prefix[:-1]}'" if prefix else ""
        raise ConfigError(f"{where}{at}: {exc}") from None


def to_mapping(config: Any) -> dict[str, Any]:
    """A dataclass config as plain JSON-friendly values (paths as strings, tuples as lists)."""

    def plain(value: Any) -> Any:
        if isinstance(value, Path):
            return str(value)
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        return value

    return {k: plain(v) for k, v in dataclasses.asdict(config).items()}


def load_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; syntax errors raise ConfigError naming the file."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def parse_assignments(assignments: list[str], where: str = "--set") -> dict[str, dict[str, Any]]:
    """`method.key=value` strings (value as a TOML literal, else a plain string) grouped by method."""
    out: dict[str, dict[str, Any]] = {}
    for text in assignments:
        target, sep, raw = text.partition("=")
        name, dot, key = target.strip().partition(".")
        if not sep or not dot or not name or not key:
            raise ConfigError(f"{where} {text!r}: expected METHOD.KEY=VALUE")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out.setdefault(name, {})[key.strip()] = value
    return out
