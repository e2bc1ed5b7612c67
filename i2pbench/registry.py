"""One plug-in mechanism for every kind of plug-in: methods, dataset converters, 2D segmenters and
synthetic raw layouts.

A plug-in is a subclass of the kind's base class with a class attribute `name`. A `Registry` finds them in
three places, in this order:
1. **built-ins**: every module of the kind's package (e.g. `i2pbench.methods`, installed from `methods/`)
   is imported and the subclasses defined there are collected, so dropping `methods/mine.py` holding a
   `Method` subclass with `name = "mine"` makes `--methods mine` work with no other edit;
2. **entry points** of the kind's group (e.g. `[project.entry-points."i2pbench.methods"] mine =
   "pkg.module:Mine"` in an outside package);
3. **runtime registration**: `registry.register(cls)` (also usable as a class decorator).
Two plug-ins of one kind with the same name are an error; an unknown name lists the known ones.

`listing()` names and summarises the plug-ins without importing the built-ins (their sources are read,
`plugin_index`), so a `--help` that lists them answers at once; `get(name)` imports only the module named like
the plug-in, or else the one its sources say declares it.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import pkgutil
from collections.abc import Iterator
from typing import Generic, TypeVar

from .errors import PluginError
from .plugin_index import DeclaredPlugin, declared_plugins, summary_of

T = TypeVar("T", bound=type)


def package_modules(package_name: str) -> Iterator[str]:
    """Dotted names of the package and every module and subpackage below it (private ones excluded)."""
    package = importlib.import_module(package_name)
    yield package_name
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{package_name}."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            yield info.name


class Registry(Generic[T]):
    """The plug-ins of one kind: subclasses of `base` (with a non-empty `name`) found in `package`, in the
    entry-point group `group`, or registered at run time."""

    def __init__(self, kind: str, base: type | str, package: str, group: str):
        """`base` is the class or its "module:Class" path, imported when first needed (`plugins` defines
        every registry so, light to import)."""
        self.kind, self._base, self.package, self.group = kind, base, package, group
        self._builtin: dict[str, T] | None = None
        self._broken: dict[str, str] = {}
        self._registered: dict[str, T] = {}
        self._declared: dict[str, DeclaredPlugin] | None = None

    @property
    def base(self) -> type:
        """The kind's base class (imported on first use when given as a path)."""
        if isinstance(self._base, str):
            module, _, qualname = self._base.partition(":")
            self._base = getattr(importlib.import_module(module), qualname)
        return self._base

    @property
    def base_name(self) -> str:
        """The base class's name, known without importing it."""
        return self._base.rpartition(":")[2] if isinstance(self._base, str) else self._base.__name__

    def _collect(self, module_name: str, found: dict[str, T]) -> None:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:  # a missing optional dependency must not hide the other modules
                self._broken[module_name] = f"{type(exc).__name__}: {exc}"
            return
        except ImportError as exc:
            self._broken[module_name] = f"{type(exc).__name__}: {exc}"
            return
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ != module.__name__ or not issubclass(cls, self.base) or cls is self.base:
                continue
            name = getattr(cls, "name", "")
            if not name or inspect.isabstract(cls):
                continue
            if name in found and found[name] is not cls:
                raise PluginError(f"two {self.kind}s are named {name!r}: {_where(found[name])} and {_where(cls)}")
            found[name] = cls

    def builtin(self) -> dict[str, T]:
        """Name -> class of every plug-in in the kind's package (imported once, then cached)."""
        if self._builtin is None:
            found: dict[str, T] = {}
            for module_name in package_modules(self.package):
                self._collect(module_name, found)
            self._builtin = found
        return self._builtin

    def declared(self) -> dict[str, DeclaredPlugin]:
        """Name -> declaration of every built-in plug-in, read from the package's sources (not imported)."""
        if self._declared is None:
            self._declared = declared_plugins(self.package, self.base_name)
        return self._declared

    def listing(self) -> dict[str, str]:
        """Name -> one-line summary of every plug-in, importing none of them: the built-ins' module
        docstrings, an entry point's target, a registered class's docstring."""
        summaries = {name: plugin.summary for name, plugin in self.declared().items()}
        summaries |= {name: f"from {point.value}" for name, point in self._entry_points().items() if name not in summaries}
        summaries |= {name: summary_of(cls.__doc__) for name, cls in self._registered.items()}
        return dict(sorted(summaries.items()))

    def _entry_points(self) -> dict[str, importlib.metadata.EntryPoint]:
        return {ep.name: ep for ep in importlib.metadata.entry_points(group=self.group)}

    def register(self, cls: T, name: str | None = None) -> T:
        """Make `cls` known under `name` (default `cls.name`) for this process; usable as a decorator."""
        key = name or getattr(cls, "name", "")
        if not key:
            raise PluginError(f"{cls.__qualname__}: a {self.kind} needs a name")
        self._registered[key] = self._checked(cls, key)
        return cls

    def unregister(self, name: str) -> None:
        """Forget a plug-in registered at run time (tests)."""
        self._registered.pop(name, None)

    def _checked(self, cls: object, name: str) -> T:
        if not (isinstance(cls, type) and issubclass(cls, self.base)):
            raise PluginError(f"{self.kind} '{name}' resolves to {cls!r}, which is not a subclass of {_where(self.base)}")
        return cls  # type: ignore[return-value]

    def names(self) -> list[str]:
        """Every name that resolves: built-in, entry points and registered."""
        return sorted(set(self.builtin()) | set(self._entry_points()) | set(self._registered))

    def get(self, name: str) -> T:
        """The class registered under `name`; PluginError listing the known names (and the built-in
        modules that failed to import) otherwise."""
        if name in self._registered:
            return self._registered[name]
        if self._builtin is None:  # fast path: the module named like the plug-in, else the one declaring it
            found: dict[str, T] = {}
            self._collect(f"{self.package}.{name.replace('-', '_')}", found)
            if name not in found and name in self.declared():
                self._collect(self.declared()[name].module, found)
            if name in found:
                return found[name]
        builtin = self.builtin()
        if name in builtin:
            return builtin[name]
        points = self._entry_points()
        if name in points:
            try:
                loaded = points[name].load()
            except Exception as exc:  # an outside package failing to import: say which one
                raise PluginError(f"{self.kind} '{name}': entry point {points[name].value!r} failed to load ({type(exc).__name__}: {exc})") from exc
            return self._checked(loaded, name)
        broken = "".join(f"\n  {module} failed to import: {why}" for module, why in sorted(self._broken.items()))
        raise PluginError(f"unknown {self.kind} '{name}'; known: {', '.join(self.names()) or 'none'}{broken}")


def _where(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
