"""`report.html`: one self-contained page (no network: the figures are inside it) whose tables hold the
numbers of `tables/*.csv`, checked as written and, where Debian's `chromium` is installed (`.ci/run`
installs it), in a real headless browser: the page opens, its screenshot is not blank, and the DOM the
browser built holds the same numbers."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import cv2
import pandas as pd
import pytest

from i2pbench.reports.build import write_report
from i2pbench.reports.run_data import compared_samples

from test_report import pictured_run  # noqa: F401  (a fixture)

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"]


class ValueCells(HTMLParser):
    """(table, block, method, column) -> data-value of every value cell of the page."""

    def __init__(self) -> None:
        super().__init__()
        self.values: dict[tuple[str, int, str, str], str] = {}
        self.table, self.method = ("", 0), ""

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table" and "data-table" in attrs:
            self.table = (attrs["data-table"], int(attrs["data-block"]))
        elif tag == "tr" and "data-method" in attrs:
            self.method = attrs["data-method"]
        elif tag == "td" and "data-value" in attrs:
            self.values[(*self.table, self.method, attrs["data-column"])] = attrs["data-value"]


def page_values(html: str) -> dict[tuple[str, int, str, str], str]:
    parser = ValueCells()
    parser.feed(html)
    return parser.values


def assert_same_numbers_as_the_csv(values: dict, tables: Path) -> None:
    csvs = sorted(tables.glob("*.csv"))
    assert csvs
    compared = 0
    for path in csvs:
        frame = pd.read_csv(path, keep_default_na=True)
        for record in frame.itertuples():
            shown = float(values[(record.table, int(record.block_index), record.method, record.column)])
            assert (math.isnan(shown) and math.isnan(record.value)) or shown == pytest.approx(record.value, rel=1e-12), (path.name, record)
            compared += 1
    assert compared == len(values)  # every value cell of the page is a CSV row, and back


@pytest.fixture()
def report(tmp_path, pictured_run):  # noqa: F811
    run, _ = pictured_run
    write_report(run.root, tmp_path / "report")
    return tmp_path / "report"


def test_the_page_is_self_contained_and_holds_the_csv_numbers(report, pictured_run):  # noqa: F811
    run, sample = pictured_run
    html = (report / "report.html").read_text()
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", html)  # nothing fetched from a network
    images = re.findall(r'src="data:image/png;base64,', html)
    assert len(images) == len(list((report / "figures").glob("*.png")))  # every figure is inside the page
    assert "How this was measured" in html and html.count("Pose prior") == 1
    [(cell, sample_id, why)] = compared_samples(run)  # the one sample: both rows answered it, one failed
    assert f"<h3>{why}: {sample_id} (cell {cell})</h3>" in html and sample_id == sample.sample_id
    assert "methods side by side, one per column" in html and "2D and 3D segments" in html
    assert_same_numbers_as_the_csv(page_values(html), report / "tables")


def chromium(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True, timeout=180, cwd=cwd)


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed (.ci/run installs it: scripts/install_chromium.sh)")
def test_the_page_opens_in_headless_chromium(report, tmp_path):
    url = (report / "report.html").resolve().as_uri()
    shot = tmp_path / "page.png"
    done = chromium(f"--screenshot={shot}", "--window-size=1200,1600", url, cwd=tmp_path)
    assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
    pixels = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    assert pixels.shape == (1600, 1200) and pixels.std() > 10  # text, tables and pictures, not a blank page
    dom = chromium("--dump-dom", url, cwd=tmp_path)
    assert dom.returncode == 0 and "<table" in dom.stdout, dom.stderr[-2000:]
    assert_same_numbers_as_the_csv(page_values(dom.stdout), report / "tables")
