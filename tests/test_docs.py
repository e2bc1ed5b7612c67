"""The documentation stays true to the tree: every doc path named in code or docs exists, the README fits on a
few screens and starts with the two commands, and every command's --help names what it does."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from i2pbench.cli import PANELS, app

REPO = Path(__file__).resolve().parents[1]
DOC_PATH = re.compile(r"\bdocs/[A-Za-z0-9_./-]+\.md\b")
SOURCES = [*REPO.glob("*.md"), *REPO.glob("docs/**/*.md"), *REPO.glob("*.toml"), *(p for d in ("i2pbench", "datasets", "methods", "reports", "bench", "scripts", "tests") for p in (REPO / d).rglob("*") if p.suffix in (".py", ".md", ".toml", ".sh"))]


def test_every_doc_path_named_in_code_or_docs_exists():
    named = {(path.relative_to(REPO), match) for path in SOURCES for match in DOC_PATH.findall(path.read_text(errors="replace"))}
    assert named, "no doc paths found: the pattern is wrong"
    missing = sorted(f"{source}: {doc}" for source, doc in named if not (REPO / doc).is_file())
    assert missing == []


def test_the_readme_is_short_and_starts_with_the_two_commands():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    commands = re.findall(r"```bash\n(.*?)```", text, flags=re.S)[0]
    assert "scripts/setup.sh" in commands and "i2pbench demo" in commands and "pytest" in commands
    ci = (REPO / ".ci" / "run").read_text()
    assert "scripts/setup.sh" in ci and "pytest" in ci  # CI runs the README's test command


@pytest.mark.parametrize("command", [name for commands in PANELS.values() for name, _ in commands])
def test_every_command_has_help(command):
    result = CliRunner().invoke(app, [command, "--help"])
    assert result.exit_code == 0 and "Usage" in result.output and len(result.output) > 200
