"""How fast the command line answers: `import i2pbench.cli`, `i2pbench --help`, `i2pbench run --help`,
`i2pbench prepare --help` (which lists the dataset converters from their sources) and `i2pbench prepare
7scenes --help` (which imports that converter for its options), each in a fresh interpreter, for this tree and for a baseline revision side by side, interleaved round by round; the
best round of each is reported (wall time, and the child's CPU time, which a loaded machine disturbs
less). Floors beside them: a bare interpreter, and `import typer.rich_utils` (what any Typer CLI with
rich help panels pays). Run:
    .venv/bin/python bench/bench_cli.py [--baseline b2ce945] [--rounds 7]
The baseline is `git archive REV` unpacked to a temporary folder and imported from there (the editable
install's finder set aside, the three top-level folders linked below `i2pbench/` as the install maps them).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tabulate import tabulate

REPO = Path(__file__).resolve().parents[1]
# import from TREE instead of the editable install: drop its finder, put TREE first on the path
FROM_TREE = "import sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f).lower()]; sys.path.insert(0, {tree!r}); "
CASES = {
    "import i2pbench.cli": "import i2pbench.cli",
    "i2pbench --help": "from i2pbench.cli import app; app(['--help'])",
    "i2pbench run --help": "from i2pbench.cli import app; app(['run', '--help'])",
    "i2pbench prepare --help": "from i2pbench.cli import app; app(['prepare', '--help'])",
    "i2pbench prepare 7scenes --help": "from i2pbench.cli import app; app(['prepare', '7scenes', '--help'])",
}
FLOORS = {"python -c pass": "pass", "import typer.rich_utils": "import typer.rich_utils"}


def timed(code: str) -> tuple[float, float]:
    """(wall s, CPU s of the child) of `python -c code`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL, env={**os.environ, "COLUMNS": "80"})
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def baseline_tree(rev: str, folder: Path) -> Path:
    """REV's files unpacked under `folder`, laid out as the install maps them."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    for name in ("datasets", "methods", "reports"):
        (folder / "i2pbench" / name).symlink_to(folder / name)
    return folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", default="b2ce945", help="git revision to compare with (default: the commit before the fast CLI)")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = FROM_TREE.format(tree=str(baseline_tree(args.baseline, Path(tmp))))
        variants = {f"{case} ({who})": prefix + code for case, code in CASES.items() for who, prefix in ((args.baseline, old), ("this tree", ""))}
        variants |= {f"floor: {name}": code for name, code in FLOORS.items()}
        best = {name: (float("inf"), float("inf")) for name in variants}
        for _ in range(args.rounds):
            for name, code in variants.items():
                wall, cpu = timed(code)
                best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    rows = [[name, f"{wall:.3f}", f"{cpu:.3f}"] for name, (wall, cpu) in best.items()]
    print(f"best of {args.rounds} rounds, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(tabulate(rows, headers=["command", "wall s", "CPU s"]))
    for case in CASES:
        old_wall, new_wall = best[f"{case} ({args.baseline})"][0], best[f"{case} (this tree)"][0]
        print(f"{case}: {old_wall / new_wall:.1f}x faster (wall), {new_wall:.3f} s")


if __name__ == "__main__":
    main()
