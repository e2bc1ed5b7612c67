"""Published numbers in the shipped protocols: they load, every value equals the number the paper's LaTeX
tables print for that method and column (tests/paper_tables.py reads them), no printed row or table is
left out, and a bad row fails loading with the file, the row and the key in the message."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from i2pbench.protocol import Protocol, ProtocolError, load_protocol, shipped_protocols
from i2pbench.published import AVG, PublishedRow, select
from paper_tables import PaperTable, number, paper_tables

PAPER = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "000_58ba7a1eb7dbf636.txt"
METRICS = {"RTE/m": "RTE_m", "RRE/deg": "RRE_deg", "Precision": "edge_precision", "Registration recall (RR)": "RR", "Inlier ratio (IR)": "IR"}
# what each table's dagger means, as a phrase its caption and every dagger row's note share
DAGGER = {"tab:res_1": "without HC-pruning", "tab:res_3": "RR threshold of 30 cm", "tab:res_5": "multiple scans", "tab:res_4": "depth input from", "tab:supp_exp_1": "HC-pruning"}
RowKey = tuple[str, str, str, str, str, str, tuple]  # protocol, table, method, cell, dataset, metric, setup


@pytest.fixture(scope="module")
def paper() -> str:
    """The paper's LaTeX source (../shared/paper), or skip the test when it is not there."""
    if not PAPER.is_file():
        pytest.skip(f"paper source not found at {PAPER}")
    return PAPER.read_text()


@pytest.fixture(scope="module")
def tables(paper) -> dict[str, PaperTable]:
    return {t.label: t for t in paper_tables(paper)}


@pytest.fixture(scope="module")
def protocols() -> dict[str, Protocol]:
    return {name: load_protocol(name) for name in shipped_protocols()}


def setup_of(row: PublishedRow) -> tuple:
    """An ablation row's switches and settings as one sortable key (empty for comparison rows)."""
    return tuple(sorted(row.switches.items())) + tuple(sorted(row.settings.items()))


def key_of(protocol: str, row: PublishedRow) -> RowKey:
    """What identifies a published row: which protocol, table, method, cell, dataset, metric and setup."""
    return (protocol, row.table, row.method, row.cell, row.dataset, row.metric, setup_of(row))


def setting(text: str) -> float | str:
    """A swept level as the protocols record it: a number where it reads as one, else the text."""
    try:
        return float(text)
    except ValueError:
        return text


class Expected:
    """What the paper prints, in the protocols' terms: values by row key and column, and each row's
    venue, RR threshold, printed gains and paper-only columns."""

    def __init__(self, tables: dict[str, PaperTable]):
        printed: dict[str, set[str]] = {}
        for table in tables.values():
            for block in table.blocks:
                if "Venue" in block.header:
                    for row in block.rows:
                        if row[1]:
                            printed.setdefault(method_name(row[0]), set()).add(row[1])
        assert all(len(v) == 1 for v in printed.values()), printed
        self.venues = {m: v.pop() for m, v in printed.items()}
        self.values: dict[tuple, float] = {}
        self.rows: dict[RowKey, dict[str, Any]] = {}

    def add(self, protocol: str, table: str, method: str, metric: str, column: str, text: str, cell: str = "", dataset: str = "", setup: tuple = (), venue: str | None = None, rr: float | None = None, paper_column: bool = False) -> None:
        value, gain = number(text)
        if value is None:  # N/A
            return
        key = (protocol, table, method, cell, dataset, metric, setup)
        self.values[key + (column,)] = value
        venue = self.venues.get(method, "") if venue is None else venue
        row = self.rows.setdefault(key, {"venue": venue, "rr_threshold_m": rr, "gain_pct": {}, "paper_columns": []})
        if gain is not None:
            row["gain_pct"][column] = gain
        if paper_column:
            row["paper_columns"].append(column)


def method_name(text: str) -> str:
    """The method as recorded: the printed name without the "(Ours)" marker."""
    return text.replace(" (Ours)", "")


def dataset_of(protocol: Protocol, labels: list[str]) -> str:
    """The one test dataset of the (single-cell) protocol whose column labels include all `labels`."""
    (cell,) = protocol.cells
    found = {t.dataset for label in labels for t in cell.test if any(t.label_of(t.scene, n) == label for n in range(1, 10))}
    assert len(found) == 1, (labels, found)
    return found.pop()


def cross_scene(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
    """Table 1: per block the metric and the columns of one cell, in the protocol's order, then AVG."""
    cells = {tuple(t.label for t in c.test): c.name for c in protocol.cells}
    for block in table.blocks:
        metric, *columns = block.header
        assert columns[-1] == AVG
        cell = cells[tuple(columns[:-1])]
        for row in block.rows:
            for column, text in zip(columns, row[1:]):
                exp.add(protocol.name, table.name, method_name(row[0]), metric, column, text, cell=cell)


def per_dataset(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
    """Table 2: per block the metric and one dataset's scene columns, then AVG (over that dataset)."""
    for block in table.blocks:
        metric, *columns = block.header
        dataset = dataset_of(protocol, columns[:-1])
        for row in block.rows:
            for column, text in zip(columns, row[1:]):
                exp.add(protocol.name, table.name, method_name(row[0]), metric, column, text, dataset=dataset)


def by_venue(exp: Expected, table: PaperTable, protocol: Protocol, dataset: str = "") -> None:
    """Methods | Venue | metrics: one value per method and metric, recorded as AVG."""
    (block,) = table.blocks
    assert block.header[:2] == ["Methods", "Venue"]
    rr_30 = "RR threshold of 30 cm" in table.caption
    for row in block.rows:
        method = method_name(row[0])
        for metric, text in zip(block.header[2:], row[2:]):
            rr = 0.30 if rr_30 and "†" in method and metric == "RR" else None
            exp.add(protocol.name, table.name, method, METRICS.get(metric, metric), AVG, text, dataset=dataset, venue=row[1], rr=rr)


def per_sequence(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
    """TUM: a block per Freiburg_0k sequence (the protocol's frk column), metrics as columns."""
    for block in table.blocks:
        sequence, *metrics = block.header
        column = "fr" + str(int(sequence.removeprefix("Freiburg_")))
        dataset = dataset_of(protocol, [column])
        for row in block.rows:
            for metric, text in zip(metrics, row[1:]):
                exp.add(protocol.name, table.name, method_name(row[0]), METRICS.get(metric, metric), column, text, dataset=dataset)


def switches(names: list[str]):
    """Check-mark columns (`names`, in order), then one column per metric."""

    def read(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
        (block,) = table.blocks
        for row in block.rows:
            setup = tuple(sorted((name, mark == "✓") for name, mark in zip(names, row)))
            for metric, text in zip(block.header[len(names) :], row[len(names) :]):
                exp.add(protocol.name, table.name, "Hg-I2P", METRICS.get(metric, metric), AVG, text, setup=setup)

    return read


def sweep(name: str):
    """The swept parameter's values as header columns, one row per metric."""

    def read(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
        (block,) = table.blocks
        for row in block.rows:
            for level, text in zip(block.header[1:], row[1:]):
                exp.add(protocol.name, table.name, "Hg-I2P", METRICS.get(row[0], row[0]), AVG, text, setup=((name, setting(level)),))

    return read


def runtime(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
    """Runtime: one `Time` row over the pipeline components (paper-only columns), in ms."""
    ((proc, *components), [(time, *values)]) = (table.blocks[0].header, table.blocks[0].rows)
    assert (proc, time) == ("Proc.", "Time") and "unit: ms" in table.caption
    for column, text in zip(components, values):
        exp.add(protocol.name, table.name, "Hg-I2P", "time_ms", column, text, paper_column=True)


def prompts(exp: Expected, table: PaperTable, protocol: Protocol) -> None:
    """Prompt density: a row per prompt setting; RR printed in percent, Time in ms."""
    (block,) = table.blocks
    assert block.header[1:] == ["RR", "Time"]
    for prompt, rr, time in block.rows:
        setup = (("prompt", prompt),)
        exp.add(protocol.name, table.name, "Hg-I2P", "RR_pct", AVG, rr, setup=setup)
        exp.add(protocol.name, table.name, "Hg-I2P", "time_ms", "Time", time, setup=setup, paper_column=True)


TABLES = {
    "tab:res_1": ("7scenes-cross-scene", cross_scene),
    "tab:res_2": ("cross-dataset", per_dataset),
    "tab:res_3": ("cross-dataset", lambda e, t, p: by_venue(e, t, p, dataset="scannet")),
    "tab:res_6": ("cross-dataset", per_sequence),
    "tab:res_5": ("kitti-finetune", by_venue),
    "tab:res_4": ("rgbdv2-standard", by_venue),
    "tab:ab_1": ("ablation-office", switches(["E1", "E2", "E3"])),
    "tab:ab_2": ("ablation-office", sweep("beta")),
    "tab:ab_3": ("ablation-office", switches(["criterion_I", "criterion_II"])),
    "tab:supp_exp_1": ("7scenes-cross-scene", by_venue),
    "tab:supp_ab_1": ("ablation-office", sweep("delta_rej")),
    "tab:supp_ab_2": ("ablation-office", sweep("tau_rej")),
    "tab:supp_ab_3": ("ablation-office", sweep("lambda_1")),
    "tab:ab_4": ("ablation-office", runtime),
    "tab:supp_ab_prompt": ("ablation-office", prompts),
}


@pytest.fixture(scope="module")
def expected(paper, tables, protocols) -> Expected:
    exp = Expected(tables)
    for label, (name, read) in TABLES.items():
        read(exp, tables[label], protocols[name])
    found = re.search(r"Hg-I2P runs at ([0-9.]+) FPS, compared to ([0-9.]+) FPS for MATR", paper)
    text = f"Appendix E text (runtime paragraph, with Table {tables['tab:ab_4'].number})"
    for method, fps in (("Hg-I2P", found.group(1)), ("MATR", found.group(2))):
        exp.add("ablation-office", text, method, "FPS", "All", fps, paper_column=True)
    return exp


def shipped_rows(protocols: dict[str, Protocol]) -> list[tuple[str, PublishedRow]]:
    """(protocol name, row) for every published row of every shipped protocol."""
    return [(name, row) for name, p in protocols.items() for row in p.published]


# ---------------------------------------------------------------- against the paper


def test_protocols_transcribe_every_paper_table(tables):
    assert sorted(TABLES) == sorted(tables)
    # numbered in source order: the TUM table (tab:res_6) prints as Table 4, RGBD-V2 (tab:res_4) as Table 6
    assert [tables[label].number for label in ("tab:res_3", "tab:res_6", "tab:res_5", "tab:res_4", "tab:ab_4")] == [3, 4, 5, 6, 14]


def test_protocol_values_equal_the_paper(protocols, expected):
    got: dict[tuple, float] = {}
    for name, row in shipped_rows(protocols):
        for column, value in row.values.items():
            key = key_of(name, row) + (column,)
            assert key not in got, f"transcribed twice: {key}"
            got[key] = value
    missing = sorted(set(expected.values) - set(got))
    extra = sorted(set(got) - set(expected.values))
    wrong = sorted((k, got[k], v) for k, v in expected.values.items() if k in got and got[k] != v)
    assert not missing, f"{len(missing)} printed values not transcribed, e.g. {missing[:5]}"
    assert not extra, f"{len(extra)} transcribed values the paper does not print, e.g. {extra[:5]}"
    assert not wrong, f"{len(wrong)} values differ from the paper (key, transcribed, printed): {wrong[:5]}"


def test_protocol_row_attributes_equal_the_paper(protocols, expected):
    """Venue (the table's, else the one the paper prints for the method elsewhere), RR threshold of
    dagger rows, printed gains and paper-only columns, row by row."""
    for name, row in shipped_rows(protocols):
        want = expected.rows[key_of(name, row)]
        got = {"venue": row.venue, "rr_threshold_m": row.rr_threshold_m, "gain_pct": row.gain_pct, "paper_columns": row.paper_columns}
        assert got == want, f"{name}: {row.describe()}"


def test_protocol_dagger_rows_say_what_the_dagger_means(protocols, tables):
    for name, row in shipped_rows(protocols):
        if "†" in row.method:
            phrase = DAGGER[row.table_label]
            assert phrase in tables[row.table_label].caption and row.note.startswith("dagger:") and phrase in row.note, row.describe()


def test_protocol_matches_point_at_the_suites_rows(protocols):
    """MATR -> matr, Hg-I2P -> hgi2p, Hg-I2P† (without HC-pruning) -> hgi2p-noprune in the comparison
    tables and the runtimes; on KITTI the dagger is the multi-scan input the protocol builds. An ablation
    setup matches where its printed IR/RR equal Table 1's office AVG of Hg-I2P or Hg-I2P†, or Table 9's
    criterion-I-only RR (hgi2p-crit1: Table 11's sweep ran criterion I alone)."""
    office = {(r.method, r.metric): r.values[AVG] for r in select(protocols["7scenes-cross-scene"].published, table="tab:res_1", cell="O")}
    [crit1] = [r for r in select(protocols["ablation-office"].published, table="tab:ab_3") if r.metric == "RR" and r.switches == {"criterion_I": True, "criterion_II": False}]
    office["Hg-I2P crit1", "RR"] = crit1.values[AVG]
    by_setup: dict[tuple, list[PublishedRow]] = {}
    for name, row in shipped_rows(protocols):
        if setup_of(row):
            by_setup.setdefault((row.table, setup_of(row)), []).append(row)
            continue
        want = {"MATR": "matr", "Hg-I2P": "hgi2p", "Hg-I2P†": "hgi2p-noprune"}.get(row.method, "")
        if row.table_label == "tab:res_5":
            want = "hgi2p" if row.method == "Hg-I2P†" else ""
        assert row.matches == want, row.describe()
    assert len(by_setup) == 26  # ablation settings: 3 + 6 + 3 + 5 + 2 + 5 + 2
    for rows in by_setup.values():
        scored = [r for r in rows if r.metric in ("IR", "RR")]
        table_9 = rows[0].table_label == "tab:ab_3"  # its own criterion-I row is the reference, not a match
        pairs = (("Hg-I2P", "hgi2p"), ("Hg-I2P†", "hgi2p-noprune")) + (() if table_9 else (("Hg-I2P crit1", "hgi2p-crit1"),))
        want = next((label for method, label in pairs if scored and all(office.get((method, r.metric)) == r.values[AVG] for r in scored)), "")
        assert {r.matches for r in rows} == {want}, rows[0].describe()


def test_protocol_timings_name_the_papers_device(protocols, paper):
    timed = [row for _, row in shipped_rows(protocols) if row.metric in ("time_ms", "FPS")]
    assert len(timed) == 5
    for row in timed:
        assert row.device == ("NVIDIA GTX 3080" if row.method == "Hg-I2P" else ""), row.describe()
        assert not row.device or f"single {row.device} GPU" in paper


# ---------------------------------------------------------------- loading and selecting


def test_shipped_protocols_carry_their_tables(protocols):
    counts = {name: (len(p.published), sum(len(r.values) for r in p.published)) for name, p in protocols.items()}
    assert counts == {
        "7scenes-cross-scene": (41, 227),
        "ablation-office": (48, 53),
        "cross-dataset": (51, 243),
        "demo": (0, 0),
        "kitti-finetune": (16, 16),
        "rgbdv2-standard": (16, 16),
        "tum-fr1rpy": (0, 0),
    }
    assert protocols["cross-dataset"].to_dict()["published"][0]["values"]["RG-1"] == 0.351


def test_protocol_rows_select_by_table_cell_metric(protocols):
    rows = protocols["7scenes-cross-scene"].published
    ir_c = select(rows, table="tab:res_1", cell="C", metric="IR")
    assert [r.method for r in ir_c] == ["MATR", "Top-I2P", "MinCD", "Hg-I2P†", "Hg-I2P"]
    assert ir_c[-1].values["C->O"] == 0.744 and ir_c[-1].values[AVG] == 0.581
    assert select(rows, table="Table 1 (tab:res_1)", cell="K", metric="IR", method="P2-Net")[0].values["K->S"] == 0.358
    assert [r.values[AVG] for r in select(rows, table="tab:supp_exp_1", metric="RTE_m")] == [0.029, 0.030, 0.027, 0.028, 0.026]
    tum = select(protocols["cross-dataset"].published, dataset="tum", metric="RRE_deg", method="Top-I2P")
    assert [r.values for r in tum] == [{"fr1": 1.179, "fr2": 1.502, "fr3": 1.294}]


MINI = """name = "mini"
[[cells]]
name = "A"
train = [{ dataset = "7scenes", scenes = ["chess"] }]
test = [
    { dataset = "7scenes", scene = "fire", label = "A->F" },
    { dataset = "rgbd-folder", label = "SE-{n}" },
    { dataset = "kitti" },
]
[[cells]]
name = "B"
train = [{ dataset = "7scenes", scenes = ["office"] }]
test = [{ dataset = "7scenes", scene = "fire", label = "B->F" }]

[[published]]
table = "Table 1 (tab:x)"
metric = "IR"
"""


def write(tmp_path: Path, row: str) -> Path:
    """The mini protocol with one published row of method X (unless `row` sets the method) and `row`'s keys."""
    path = tmp_path / "mini.toml"
    path.write_text(MINI + ("" if "method =" in row else 'method = "X"\n') + row + "\n")
    return path


def test_a_users_protocol_carries_its_own_rows(tmp_path):
    path = write(tmp_path, 'cell = "A"\nvalues = { "A->F" = 0.5, SE-3 = 0.25, SE-12 = 1, AVG = 0.4, Ours = 2 }\npaper_columns = ["Ours"]\nsettings = { k = 3 }')
    (row,) = load_protocol(path).published
    assert row.values == {"A->F": 0.5, "SE-3": 0.25, "SE-12": 1.0, AVG: 0.4, "Ours": 2.0} and row.settings == {"k": 3.0}
    (row,) = load_protocol(write(tmp_path, 'values = { "A->F" = 0.5, "B->F" = 0.6 }')).published  # cell "" = every cell
    assert row.cell == "" and row.values["B->F"] == 0.6


@pytest.mark.parametrize(
    "row, message",
    [
        ('cell = "A"\nvalues = { "A->X" = 0.5 }', r"published\[0\] \(X / Table 1 \(tab:x\) / IR, cell 'A'\): key 'values.A->X' is neither a column label \(A->F, SE-\{n\}\) nor AVG"),
        ('cell = "A"\nvalues = { "B->F" = 0.5 }', r"key 'values.B->F' is neither a column label"),
        ('cell = "A"\nvalues = { SE-x = 0.5 }', r"key 'values.SE-x'"),
        ('cell = "A"\ndataset = "kitti"\nvalues = { "09" = 0.5 }', r"dataset 'kitti'\): key 'values.09' is neither a column label \(none fixed\)"),
        ('cell = "A"\ndataset = "7scenes"\nvalues = { SE-1 = 0.5 }', r"key 'values.SE-1'"),
        ('cell = "C"\nvalues = { AVG = 0.5 }', r"published\[0\] .*: unknown cell 'C'; the protocol's cells: A, B"),
        ('cell = "B"\ndataset = "tum"\nvalues = { AVG = 0.5 }', r"key 'dataset': 'tum' is not tested there; datasets: 7scenes"),
        ('cell = "A"\nvalues = { "A->F" = 0.5 }\npaper_columns = ["A->F"]', r"'paper_columns' lists 'A->F', which is a column label"),
        ("values = { AVG = 0.5 }\nvalus = 1", r"unknown key 'published\[0\].valus'"),
        ("values = { AVG = nan }", r"in 'published\[0\]'.*values.AVG must be a finite number"),
        ('values = { AVG = "0.5" }', r"values.AVG must be a finite number"),
        ("values = {}", r"'values' is empty"),
        ('method = ""\nvalues = { AVG = 0.5 }', r"'method' must be non-empty"),
        ("values = { AVG = 0.5 }\ngain_pct = { RR = 1.0 }", r"gain_pct keys \['RR'\] are not keys of 'values'"),
        ("values = { AVG = 0.5 }\nswitches = { E1 = 1 }", r"switches \['E1'\] must be true or false"),
        ("values = { AVG = 0.5 }\nrr_threshold_m = -0.3", r"rr_threshold_m must be positive"),
    ],
)
def test_protocol_with_a_bad_row_fails_naming_file_row_and_key(tmp_path, row, message):
    path = write(tmp_path, row)
    with pytest.raises(ProtocolError, match=message) as info:
        load_protocol(path)
    assert str(path) in str(info.value)
