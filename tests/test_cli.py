"""The command line reads in one screen and starts at once: `i2pbench --help` lists every command with a
one-line summary in workflow panels within 80x40, each command's help opens with that line at 80 columns,
and importing the CLI pulls in none of the heavy libraries (the commands import them when they run)."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys

import pytest

from i2pbench.cli import PANELS

COMMANDS = [(panel, name, module) for panel, commands in PANELS.items() for name, module in commands]
HEAVY = ("pandas", "scipy", "torch", "open3d", "cv2", "pyarrow", "numpy", "matplotlib")


def cli(*args: str) -> str:
    """`i2pbench ARGS` in a fresh interpreter on an 80-column terminal; its stdout."""
    done = subprocess.run([sys.executable, "-m", "i2pbench.cli", *args], capture_output=True, text=True, env={**os.environ, "COLUMNS": "80", "LINES": "40"}, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def summary(module) -> str:
    """The first line of a command's docstring: what the command list shows."""
    return inspect.getdoc(module.main).splitlines()[0]


def test_the_command_list_fits_one_80x40_screen_in_workflow_panels():
    text = cli("--help")
    lines = text.rstrip("\n").splitlines()
    assert len(lines) <= 40 and max(len(line) for line in lines) <= 80
    order = [name for _, name, _ in COMMANDS]
    assert order == ["download", "synth", "prepare", "validate", "inspect", "show", "segment", "migrate", "train", "run", "score", "evaluate", "report", "demo"]
    listed = [line.split()[1] for line in lines if line.startswith("│ ") and line.split()[1] in order]
    assert listed == order
    for panel, name, module in COMMANDS:
        row = next(line for line in lines if line.startswith(f"│ {name} "))
        assert summary(module) == row.strip("│ ").removeprefix(name).strip(), f"{name}: its summary wraps or differs"
        assert text.index(f"─ {panel} ") < text.index(row)  # the panel heads the command


@pytest.mark.parametrize(("name", "module"), [(name, module) for _, name, module in COMMANDS])
def test_every_command_help_opens_with_its_summary_at_80_columns(name, module):
    lines = cli(name, "--help").splitlines()
    assert max(len(line) for line in lines) <= 80
    assert summary(module) in [line.strip() for line in lines]


def test_importing_the_cli_imports_no_heavy_library():
    code = "import sys, i2pbench.cli; print(' '.join(sorted(m for m in sys.modules if '.' not in m)))"
    loaded = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120).stdout.split())
    assert "typer" in loaded and "i2pbench" in loaded  # the probe really lists the modules
    assert sorted(loaded.intersection(HEAVY)) == []


def test_prepare_help_lists_every_converter_without_importing_one():
    code = ("import sys, io, contextlib\nfrom i2pbench.cli import app\nout = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n    try:\n        app(['prepare', '--help'])\n    except SystemExit:\n        pass\n"
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in HEAVY or m.startswith('i2pbench.datasets') or m == 'i2pbench.plugins')))\n"
            "print(out.getvalue())")
    done = subprocess.run([sys.executable, "-c", f"HEAVY = {HEAVY!r}\n" + code], capture_output=True, text=True, check=True, timeout=120, env={**os.environ, "COLUMNS": "200"})
    imported, text = done.stdout.split("\n", 1)
    assert imported == "i2pbench.plugins"  # the registry was asked (the probe sees it), no converter nor heavy library came in
    rows = {line.strip("│ ").split()[0]: line for line in text.splitlines() if line.startswith("│ ")}
    from i2pbench.plugins import CONVERTERS

    assert {"7scenes", "kitti", "tum", "scannet", "rgbdv2", "rgbd-folder"} <= set(CONVERTERS.names())
    for name in CONVERTERS.names():
        module_doc = inspect.getdoc(inspect.getmodule(CONVERTERS.get(name))).splitlines()[0]
        assert module_doc.split()[1] in rows[name], f"{name}: its row does not show its module's summary"
    assert "<scene>/{TrainSplit.txt" in rows["7scenes"] and "depth.png, pose.txt}}" in rows["7scenes"]  # the wrapped code span whole


def test_a_dataset_prepare_help_still_lists_its_own_options():
    text = cli("prepare", "kitti", "--help")
    assert "--camera" in text and "--fuse-scans" in text and "--raw" in text


def test_help_shows_placeholders_and_brackets_literally():
    wide = {**os.environ, "COLUMNS": "250"}
    run, evaluate = (subprocess.run([sys.executable, "-m", "i2pbench.cli", name, "--help"], capture_output=True, text=True, env=wide, timeout=120).stdout for name in ("run", "evaluate"))
    assert "a [variants] label" in run and "DATA/<dataset>/<scene>/part-*.parquet" in evaluate  # neither markup nor tags eaten
