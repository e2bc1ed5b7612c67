"""Matplotlib helpers every report figure shares: the Agg backend, titles with the run's warnings, a
legend that sits beneath the axes (never over a curve), method labels with their marks, saving."""

from __future__ import annotations

import textwrap
from pathlib import Path

from .run_data import RunData


def pyplot():
    """matplotlib.pyplot on the Agg backend (figures are made with `layout="constrained"`, which keeps
    titles, suptitles and the legend beneath the axes clear of each other)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def label_of(run: RunData, method: str) -> str:
    """A method row's name with the dagger of rows that read the ground truth."""
    return method + (" †" if method in run.oracle_methods else "")


def legend_below(fig, axes) -> None:
    """One legend for the figure, beneath its axes, with every distinct label of them once."""
    entries: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    if entries:
        fig.legend(list(entries.values()), list(entries), loc="outside lower center", ncol=min(4, len(entries)), fontsize=8, frameon=False)


def suptitle(fig, run: RunData, title: str) -> None:
    """The figure's title, with the run's leak warnings wrapped beneath it in red."""
    width = int(fig.get_figwidth() * 14)
    warning = "\n".join(textwrap.fill(w, width) for w in run.leak_warnings)
    if warning:
        title = f"{title}\n{warning}" if title else warning
    if title:
        fig.suptitle(title, fontsize=8 if warning else 10, color="red" if warning else "black")


def save(fig, path: Path) -> Path:
    """Write the figure (everything drawn, the legend beneath the axes included) and close it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    return path
