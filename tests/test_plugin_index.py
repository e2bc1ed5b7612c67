"""Reading a package's sources finds its plug-ins as importing would: through intermediate classes, with a
name given by a module constant, each summarised by its module's first paragraph, skipping private modules and classes that do not derive from the base."""

from __future__ import annotations

import textwrap

from i2pbench.plugin_index import DeclaredPlugin, declared_plugins


def write_package(root, files: dict[str, str]) -> None:
    for relative, text in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


def test_plugins_are_found_through_subclasses_constants_and_subpackages(tmp_path, monkeypatch):
    write_package(tmp_path / "toyplugins", {
        "__init__.py": '"""Toy plug-ins."""\n',
        "base.py": '"""The base."""\nclass Widget:\n    name = ""\n',
        "plain.py": '"""Plain widgets: `a\n   <wrapped> span`.\n\nMore text."""\nfrom .base import Widget\n\nclass Plain(Widget):\n    name = "plain"\n',
        "family/__init__.py": '',
        "family/parent.py": '"""Parents."""\nimport toyplugins.base as b\n\nclass Parent(b.Widget):\n    """No name: not a plug-in itself."""\n',
        "family/child.py": '"""Children."""\nfrom typing import ClassVar\nfrom .parent import Parent\nKIND = "child-widget"\n\nclass Child(Parent):\n    name: ClassVar[str] = KIND\n',
        "unrelated.py": '"""Not widgets."""\nclass Gadget:\n    name = "gadget"\n',
        "_private.py": '"""Hidden."""\nfrom .base import Widget\n\nclass Hidden(Widget):\n    name = "hidden"\n',
    })  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    found = declared_plugins("toyplugins", "Widget")
    assert found == {
        "plain": DeclaredPlugin("plain", "toyplugins.plain", "Plain widgets: `a <wrapped> span`."),
        "child-widget": DeclaredPlugin("child-widget", "toyplugins.family.child", "Children."),
    }
    assert declared_plugins("toyplugins", "Gadget") == {}  # only subclasses count, not the base itself
