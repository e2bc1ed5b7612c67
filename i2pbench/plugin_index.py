"""The built-in plug-ins of a package found by reading its sources, without importing them: what a
`--help` listing needs (each plug-in's name and summary) and which module to import for one name.

A plug-in here is a class whose bases lead, by class name, to the kind's base class and whose body sets
`name` to a string literal or to a module-level string constant, the same rule `Registry` applies to the imported classes (`tests/test_registry.py`
checks that both find the same plug-ins in every shipped package).
"""

from __future__ import annotations

import ast
import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class DeclaredPlugin:
    """One plug-in as its source declares it."""

    name: str
    module: str  # dotted name of the module defining the class
    summary: str  # first paragraph of that module's docstring, on one line ('' without one)


@dataclass(frozen=True)
class _ClassSource:
    bases: tuple[str, ...]
    plugin_name: str | None
    module: str
    summary: str


def _source_files(package: str) -> Iterator[tuple[Path, str]]:
    """(file, dotted module name) of every public module below `package`, read from its spec's folders."""
    spec = importlib.util.find_spec(package)
    for folder in (spec.submodule_search_locations or []) if spec else []:
        root = Path(folder)
        for path in sorted(root.rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if any(part.startswith("_") for part in parts):
                continue
            yield path, ".".join((package, *parts))


def _assigned(body: list[ast.stmt]) -> dict[str, ast.expr]:
    """Variable -> the expression of its last plain assignment (`X = ...` or `X: T = ...`) in `body`."""
    found: dict[str, ast.expr] = {}
    for statement in body:
        if isinstance(statement, ast.Assign):
            found.update({t.id: statement.value for t in statement.targets if isinstance(t, ast.Name)})
        elif isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name) and statement.value is not None:
            found[statement.target.id] = statement.value
    return found


def _string(node: ast.expr | None, constants: dict[str, ast.expr]) -> str | None:
    """A string literal, or the string literal a module-level constant holds; None otherwise."""
    if isinstance(node, ast.Name):
        node = constants.get(node.id)
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _base_name(node: ast.expr) -> str:
    return node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else ""


def summary_of(docstring: str | None) -> str:
    """A docstring's first paragraph on one line (a code span that wraps stays whole)."""
    return " ".join((docstring or "").strip().split("\n\n")[0].split())


def _classes(tree: ast.Module, module: str) -> Iterator[tuple[str, _ClassSource]]:
    """(class name, what the plug-in rule needs of it) for each top-level class of a parsed module."""
    summary = summary_of(ast.get_docstring(tree))
    constants = _assigned(tree.body)
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            plugin_name = _string(_assigned(node.body).get("name"), constants) or None
            yield node.name, _ClassSource(tuple(_base_name(b) for b in node.bases), plugin_name, module, summary)


def declared_plugins(package: str, base_name: str) -> dict[str, DeclaredPlugin]:
    """Plug-in name -> its declaration, for the classes below `package` that derive from a class named
    `base_name` (directly or through other classes of the package) and set `name` to a string.

    Only the modules that mention the base class's name, or the name of a class found to derive from it,
    are parsed (a module defining a subclass names its base), until no new subclass turns up."""
    texts = {module: path.read_bytes() for path, module in _source_files(package)}
    classes: dict[str, list[_ClassSource]] = {}

    def derives(class_name: str, seen: frozenset[str] = frozenset()) -> bool:
        if class_name == base_name:
            return True
        return class_name not in seen and any(derives(b, seen | {class_name}) for source in classes.get(class_name, []) for b in source.bases)

    wanted = {base_name}
    while todo := [module for module, text in texts.items() if any(name.encode() in text for name in wanted)]:
        for module in todo:
            for class_name, source in _classes(ast.parse(texts.pop(module), module), module):
                classes.setdefault(class_name, []).append(source)
        wanted = {name for name in classes if derives(name)} - {base_name}
    return {source.plugin_name: DeclaredPlugin(source.plugin_name, source.module, source.summary)
            for name, sources in classes.items() for source in sources if source.plugin_name and name != base_name and derives(name)}
