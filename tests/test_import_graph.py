"""No import circles inside the package: every `import` in the modules of `i2pbench`, `i2pbench.datasets`,
`i2pbench.methods` and `i2pbench.reports` (those inside functions and `if TYPE_CHECKING:` included, since
they tie the modules together just the same) forms a graph with no cycle."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import i2pbench

REPO = Path(i2pbench.__file__).resolve().parents[1]
# package -> its source folder (the three top-level folders install below i2pbench, pyproject.toml)
PACKAGES = {"i2pbench": REPO / "i2pbench", "i2pbench.datasets": REPO / "datasets", "i2pbench.methods": REPO / "methods", "i2pbench.reports": REPO / "reports"}


def modules() -> dict[str, Path]:
    """Dotted module name -> file, of every module of the four packages."""
    out = {}
    for package, root in PACKAGES.items():
        for path in root.rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package, *parts])] = path
    return out


def imported(name: str, path: Path, known: set[str]) -> set[str]:
    """The package modules `name` (at `path`) imports, relative imports resolved; `from X import y`
    counts as importing X.y when that is a module, else X."""
    is_package = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_package else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:  # `import a.b.c` imports the deepest known module
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports."""
    found = modules()
    return {name: imported(name, path, set(found)) for name, path in found.items()}


def test_the_graph_is_read_right():
    graph = import_graph()
    assert len(graph) > 150
    assert "i2pbench.published" in graph["i2pbench.protocol"]  # from .published import ...
    assert "i2pbench.reports.tables" in graph["i2pbench.reports.contents"]
    assert "i2pbench.runner" in graph["i2pbench.commands.run"]  # an import inside a function counts
    assert "i2pbench.reports.captions" in graph["i2pbench.reports.tables"]  # from . import captions


def test_no_import_circles():
    # a submodule importing its own package (`from ..convert import X` inside convert/) is how a package
    # re-exports, not a circle between modules
    graph = {name: {t for t in targets if not name.startswith(t + ".")} for name, targets in import_graph().items()}
    try:
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        raise AssertionError(f"import circle: {' -> '.join(exc.args[1])}") from None
    assert len(order) == len(graph)
