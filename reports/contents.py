"""What a report holds: every table, in the paper's order. A module of its own so that the table
builders (`tables`, `ablations`, `runtime`) import one way: the later ones build on `tables`' pieces and
this module calls them all."""

from __future__ import annotations

from .ablations import ablation_tables
from .model import Table
from .run_data import RunData
from .runtime import paper_runtime_table
from .tables import SceneStats, compact_tables, cross_scene_table, per_dataset_table, pose_error_tables, runtime_table


def all_tables(run: RunData) -> list[Table]:
    """Every table a report writes, in the paper's order."""
    stats = SceneStats(run)
    tables = [cross_scene_table(run, stats), per_dataset_table(run, stats), *compact_tables(run, stats), *ablation_tables(run, stats), *pose_error_tables(run, stats)]
    return tables + [runtime_table(run), *paper_runtime_table(run)]
