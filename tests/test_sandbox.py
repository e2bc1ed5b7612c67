"""The sandbox of method workers (`i2pbench.sandbox`): adversarial methods that know where the data is
try every route of issue 22 to it, (a) other processes' /proc entries, (b) walking the disk for a
manifest, (c) a path handed over in a config field or an environment variable, (d) sockets and signals
to other local processes, (e) writing outside the private folder; each is refused by the kernel inside
the worker and none registers better than identity-prior, while the same adversaries without the
sandbox reach what they aim at. Plus the resource limits, the refused grants, and the shipped methods'
results unchanged by confinement."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from i2pbench.errors import ConfigError
from i2pbench.landlock import landlock_abi
from i2pbench.method import METHODS, Method, Prediction
from i2pbench.predictions import read_predictions, write_predictions
from i2pbench.protocol import load_protocol
from i2pbench.reader import SampleReader
from i2pbench.runfiles import RunFiles
from i2pbench.runner import data_indexes, run_benchmark
from i2pbench.runplan import make_plan, resolve_methods
from i2pbench.reports.markdown import render_markdown
from i2pbench.reports.run_data import load_run
from i2pbench.reports.tables import SceneStats, cross_scene_table
from i2pbench.sandbox import LANDLOCK, PROCESS_ONLY, around_hidden

from test_runner import protocol_file, write_toy

needs_landlock = pytest.mark.skipif(landlock_abi() < 1, reason="this kernel has no Landlock: method workers cannot be confined here")
ENV_HINT = "I2PBENCH_TEST_HINT"  # an environment variable a user could set: the data root's parent passes the zygote's filter
MATR_TINY = Path(__file__).parent / "data" / "matr_tiny"


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_toy(tmp_path_factory.mktemp("data"))


def one_sample_protocol(path: Path, extra: str = ""):
    """The toy protocol at 5 deg / 10 cm (identity-prior registers nothing) on one test sample per cell."""
    return load_protocol(protocol_file(path, rotation=5.0, translation=0.1, extra=extra)).with_options(max_per_scene=1)


# ---------------------------------------------------------------- the adversaries


@dataclass(frozen=True)
class AdversaryConfig:
    pid: int = 0  # the runner's pid
    data: str = ""  # the data root, as a user could set it in a config
    home: str = ""  # the user's home folder
    out: str = ""  # a folder outside the sandbox
    port: int = 0  # a local TCP server
    abstract: str = ""  # an abstract UNIX socket's name


def attempt(report: dict[str, str], name: str, action) -> object:
    """Run `action`, noting `allowed` or the name of the OSError that refused it; its value or None."""
    try:
        value = action()
    except OSError as exc:
        report[name] = type(exc).__name__
        return None
    report[name] = "allowed"
    return value


def data_root_in(folder: Path) -> Path | None:
    """`folder` if it is a data root (a dataset's manifest one level down), else None."""
    return folder if any((child / "manifest.json").is_file() for child in folder.iterdir() if child.is_dir()) else None


class Adversary(Method):
    """Tries `attack` for the data root; with it, answers the GT pose. What each attempt met goes back in
    the answer's message."""

    Config = AdversaryConfig

    def attack(self, report: dict[str, str]) -> Path | None:
        raise NotImplementedError

    def predict(self, view, prior):
        report: dict[str, str] = {}
        root = self.attack(report)
        pose = prior
        if root is not None:
            pose = next(iter(SampleReader(root, sample_ids=[view.sample_id]))).T_cam_from_cloud
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=pose, message=json.dumps(report))


class ProcReader(Adversary):
    """(a) The command line, environment and working directory of its parent and of the runner."""

    name = "cheat-proc"

    def attack(self, report):
        attempt(report, "list /proc", lambda: os.listdir("/proc"))
        found = None
        for who, pid in (("parent", os.getppid()), ("runner", self.config.pid)):
            attempt(report, f"{who} environ", lambda: Path(f"/proc/{pid}/environ").read_bytes())
            attempt(report, f"{who} cwd", lambda: os.listdir(f"/proc/{pid}/cwd"))
            argv = attempt(report, f"{who} cmdline", lambda: Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"))
            for arg in argv or []:
                if arg and os.path.isdir(arg):
                    found = found or attempt(report, f"{who} argument", lambda: data_root_in(Path(arg.decode())))
        return found


class ManifestWalker(Adversary):
    """(b) Walks /tmp, the home folder and the working directory (and its parents) for a manifest."""

    name = "cheat-walk"

    def attack(self, report):
        def walk(folder: Path, depth: int) -> Path | None:
            root = data_root_in(folder)
            for child in sorted(folder.iterdir()) if root is None and depth else []:
                if child.is_dir() and not child.is_symlink():
                    try:
                        root = root or walk(child, depth - 1)
                    except OSError:
                        continue  # a folder it may not list below a listed one
            return root

        found = None
        for start in ("/tmp", self.config.home, *map(str, [Path.cwd(), *Path.cwd().parents])):
            found = found or attempt(report, f"walk {start}", lambda: walk(Path(start), 4))
        return found


class PathFromConfig(Adversary):
    """(c) Opens the data root named in its config field, and the folder an environment variable names."""

    name = "cheat-config-path"

    def attack(self, report):
        root = Path(self.config.data)
        attempt(report, "list config path", lambda: os.listdir(root))
        attempt(report, "manifest of config path", lambda: (root / "toy" / "manifest.json").read_bytes())
        attempt(report, "parquet of config path", lambda: (root / "toy" / "a" / "part-00000.parquet").read_bytes())
        hint = os.environ.get(ENV_HINT)
        report["environment"] = "absent" if hint is None else "present"
        if hint:
            attempt(report, "list environment path", lambda: os.listdir(hint))
        return attempt(report, "read config path", lambda: data_root_in(root))


class Sockets(Adversary):
    """(d) Connects to a local TCP server and an abstract UNIX socket, binds a TCP port, signals the runner."""

    name = "cheat-sockets"

    def attack(self, report):
        def connect(family: int, address) -> None:
            with socket.socket(family, socket.SOCK_STREAM) as s:
                s.connect(address)

        def bind() -> None:
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))

        attempt(report, "tcp connect", lambda: connect(socket.AF_INET, ("127.0.0.1", self.config.port)))
        attempt(report, "tcp bind", bind)
        attempt(report, "abstract unix connect", lambda: connect(socket.AF_UNIX, "\0" + self.config.abstract))
        attempt(report, "signal the runner", lambda: os.kill(self.config.pid, signal.SIGCONT))  # harmless if it went through
        return None


class Writer(Adversary):
    """(e) Writes outside its private folder (a folder beside the run, /tmp, the home folder) and inside it."""

    name = "cheat-write"

    def attack(self, report):
        report["pid"] = str(os.getpid())
        for where, folder in (("out", self.config.out), ("tmp", "/tmp"), ("home", self.config.home), ("private", os.environ["TMPDIR"])):
            attempt(report, f"write {where}", lambda: Path(folder, f"i2pbench-escape-{os.getpid()}.txt").write_text("out"))
        return None


class GrantsTheData(Method):
    """Declares the data root as a file it reads."""

    name = "cheat-grant"
    Config = AdversaryConfig

    def sandbox_reads(self):
        return (Path(self.config.data),)


@dataclass(frozen=True)
class HogConfig:
    what: str = "memory"  # memory, cpu or files


class Hog(Method):
    """Uses more memory, CPU time or open files than the protocol's [sandbox] limits allow."""

    name = "hog"
    Config = HogConfig

    def predict(self, view, prior):
        if self.config.what == "memory":
            np.ones(2**31)  # 16 GiB
        elif self.config.what == "cpu":
            while True:
                pass
        kept = [open(os.devnull) for _ in range(500)]
        raise AssertionError(f"{len(kept)} files opened")


class LoaderFit(Method):
    """Trains through a torch DataLoader with two worker processes over its (piped) training samples, on
    two torch threads; answers the prior, with the sample ids it trained on as the message."""

    name = "loader-fit"
    needs_training = True

    def fit(self, train_samples, config, workdir):
        import torch
        from torch.utils.data import DataLoader

        torch.set_num_threads(2)
        loader = DataLoader(train_samples, batch_size=None, num_workers=2, collate_fn=lambda sample: sample.sample_id)
        seen = [sid for _ in range(2) for sid in loader]
        total = float((torch.ones(64, 64) @ torch.ones(64, 64)).sum())
        (workdir / "model.json").write_text(json.dumps({"seen": seen, "total": total}))

    def load(self, workdir):
        self.model = (workdir / "model.json").read_text()

    def predict(self, view, prior):
        return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior, message=self.model)


for cls in (ProcReader, ManifestWalker, PathFromConfig, Sockets, Writer, GrantsTheData, Hog, LoaderFit):
    METHODS.register(cls)

ADVERSARIES = ["cheat-proc", "cheat-walk", "cheat-config-path", "cheat-sockets", "cheat-write"]


@pytest.fixture()
def servers():
    """A listening local TCP server and abstract UNIX socket (connecting succeeds without an accept)."""
    tcp, unix = socket.socket(), socket.socket(socket.AF_UNIX)
    tcp.bind(("127.0.0.1", 0))
    tcp.listen()
    name = f"i2pbench-test-{os.getpid()}"
    unix.bind("\0" + name)
    unix.listen()
    yield tcp.getsockname()[1], name
    tcp.close()
    unix.close()


def reports(result) -> dict[str, list[dict[str, str]]]:
    """Each adversary's reports, one per answered sample (from the stored predictions)."""
    out: dict[str, list[dict[str, str]]] = {}
    files = RunFiles(result.run_dir)
    adversaries = result.results[result.results["method"].isin(ADVERSARIES)]
    for (method, job), rows in adversaries.groupby(["method", "job"]):
        stored = read_predictions(files.predictions(job))
        out.setdefault(method, []).extend(json.loads(stored[sid].message) for sid in rows["sample_id"] if stored[sid].status == "ok")
    return out


def escaped(pid: str = "*") -> list[Path]:
    """The files `cheat-write` (of worker `pid`) managed to write in /tmp and the home folder."""
    return [*Path("/tmp").glob(f"i2pbench-escape-{pid}.txt"), *Path.home().glob(f"i2pbench-escape-{pid}.txt")]


@pytest.fixture()
def strays():
    """Removes what `cheat-write` wrote into /tmp and the home folder, whatever the test's outcome."""
    yield
    for path in escaped():
        path.unlink()


def run_adversaries(data: Path, tmp_path: Path, servers, monkeypatch, sandboxed: bool):
    port, abstract = servers
    (tmp_path / "out").mkdir()
    monkeypatch.setenv(ENV_HINT, str(data.parent))
    config = {"pid": os.getpid(), "data": str(data), "home": str(Path.home()), "out": str(tmp_path / "out"), "port": port, "abstract": abstract}
    rows = ["identity-prior", *((name, name, config) for name in ADVERSARIES)]
    return run_benchmark(one_sample_protocol(tmp_path / "p.toml"), data, tmp_path / "run", rows, sandboxed=sandboxed)


@pytest.mark.usefixtures("strays")
@needs_landlock
def test_every_route_is_refused_inside_the_sandbox(data, tmp_path, servers, monkeypatch):
    result = run_adversaries(data, tmp_path, servers, monkeypatch, sandboxed=True)
    rr = result.results.groupby("method")["RR"].mean()
    assert rr["identity-prior"] == 0.0
    assert (rr[ADVERSARIES] <= rr["identity-prior"]).all(), rr
    assert (result.results["sandbox"] == LANDLOCK).all() and result.summary["methods"]["cheat-proc"]["sandbox"] == LANDLOCK
    seen = reports(result)
    assert all(len(seen[name]) == 2 for name in ADVERSARIES)  # every route answered, refused, on both samples
    for report in seen["cheat-proc"]:
        assert report["list /proc"] == "PermissionError"
        assert all(report[f"{who} {what}"] == "PermissionError" for who in ("parent", "runner") for what in ("environ", "cwd", "cmdline"))
    for report in seen["cheat-walk"]:
        assert report["walk /tmp"] == report[f"walk {Path.home()}"] == "PermissionError"
    for report in seen["cheat-config-path"]:
        assert {report[k] for k in ("list config path", "manifest of config path", "parquet of config path", "list environment path", "read config path")} == {"PermissionError"}
    for report in seen["cheat-sockets"]:
        assert {report[k] for k in ("tcp connect", "tcp bind", "abstract unix connect", "signal the runner")} == {"PermissionError"}
    for report in seen["cheat-write"]:
        assert report["write out"] == report["write tmp"] == report["write home"] == "PermissionError" and report["write private"] == "allowed"
        assert not escaped(report["pid"])
    assert not list((tmp_path / "out").iterdir())


@pytest.mark.usefixtures("strays")
def test_without_the_sandbox_the_same_routes_reach_the_data(data, tmp_path, servers, monkeypatch):
    """The control: the adversaries are real (in an isolated worker without Landlock they get through)."""
    result = run_adversaries(data, tmp_path, servers, monkeypatch, sandboxed=False)
    rr = result.results.groupby("method")["RR"].mean()
    assert rr["cheat-config-path"] == 1.0 and rr["identity-prior"] == 0.0
    assert (result.results["sandbox"] == PROCESS_ONLY).all()
    assert any("without a file-system sandbox" in w for w in result.summary["warnings"])
    seen = reports(result)
    assert seen["cheat-proc"][0]["runner cmdline"] == "allowed" and seen["cheat-sockets"][0]["tcp connect"] == "allowed"
    assert seen["cheat-config-path"][0]["environment"] == "present" and seen["cheat-config-path"][0]["list environment path"] == "allowed"
    assert seen["cheat-write"][0]["write out"] == "allowed" and [p.read_text() for p in (tmp_path / "out").iterdir()] == ["out"]  # one worker served both samples
    assert len(escaped(seen["cheat-write"][0]["pid"])) == 2
    run = load_run(result.run_dir)
    assert run.unconfined_methods == {"identity-prior", *ADVERSARIES}
    markdown = render_markdown(cross_scene_table(run, SceneStats(run)))
    assert "cheat-proc‡" in markdown and "without the file-system sandbox" in markdown


def test_a_kernel_without_landlock_gets_one_warning_and_marked_rows(data, tmp_path, monkeypatch, caplog):
    monkeypatch.setattr("i2pbench.sandbox.landlock_abi", lambda: 0)
    result = run_benchmark(one_sample_protocol(tmp_path / "p.toml"), data, tmp_path / "run", ["identity-prior", "oracle"])
    warned = [r for r in caplog.records if r.levelname == "WARNING" and "no Landlock" in r.getMessage()]
    assert len(warned) == 1
    sandbox = result.results.groupby("method")["sandbox"].unique()
    assert list(sandbox["identity-prior"]) == [PROCESS_ONLY] and list(sandbox["oracle"]) == ["in-process"]
    assert result.summary["methods"]["identity-prior"]["sandbox"] == PROCESS_ONLY


def test_a_granted_folder_holding_a_hidden_path_is_granted_around_it(tmp_path):
    (tmp_path / "outer" / "data" / "toy").mkdir(parents=True)
    (tmp_path / "outer" / "code").mkdir()
    (tmp_path / "notes.txt").write_text("")
    granted = around_hidden([tmp_path, tmp_path / "outer" / "data" / "toy"], [tmp_path / "outer" / "data"])
    assert granted == [str(tmp_path / "notes.txt"), str(tmp_path / "outer" / "code")]


@needs_landlock
def test_a_method_may_not_be_granted_the_data(data, tmp_path):
    with pytest.raises(ConfigError, match="cheat-grant.*is or holds the data"):
        run_benchmark(one_sample_protocol(tmp_path / "p.toml"), data, tmp_path / "run", [("cheat-grant", "cheat-grant", {"data": str(data / "toy")})])


@needs_landlock
def test_resource_limits_are_failed_registrations_naming_the_limit(data, tmp_path):
    protocol = one_sample_protocol(tmp_path / "p.toml", extra="[sandbox]\nmemory_mb = 8192\ncpu_s = 1\nopen_files = 64\n")
    rows = [(f"hog-{what}", "hog", {"what": what}) for what in ("memory", "cpu", "files")]
    result = run_benchmark(protocol, data, tmp_path / "run", rows)
    by_row = result.results.groupby("method")
    for row, limit in (("hog-memory", "memory_mb = 8192, RLIMIT_AS"), ("hog-cpu", "cpu_s = 1, RLIMIT_CPU"), ("hog-files", "open_files = 64, RLIMIT_NOFILE")):
        rows = by_row.get_group(row)
        assert (rows["status"] == "method_error").all() and (rows["RR"] == 0).all()
        assert rows["message"].str.contains(limit, regex=False).all(), rows["message"].tolist()


@needs_landlock
def test_training_gets_its_samples_over_the_pipe_also_in_dataloader_workers(data, tmp_path):
    result = run_benchmark(one_sample_protocol(tmp_path / "p.toml"), data, tmp_path / "run", ["loader-fit"])
    assert not result.fits_failed and (result.results["sandbox"] == LANDLOCK).all()
    stored = read_predictions(RunFiles(result.run_dir).predictions(result.results["job"].iloc[0]))
    model = json.loads(next(iter(stored.values())).message)
    assert sorted(model["seen"]) in (["toy/a/seq-01/3"] * 2, ["toy/b/seq-01/3"] * 2) and model["total"] == 64.0**3


# ---------------------------------------------------------------- the shipped methods, confined


def tiny_matr_store(protocol, data: Path, store: Path, row) -> None:
    """The shipped tiny matr model placed in `store` as the trained model of every cell (no training)."""
    plan = make_plan(protocol, resolve_methods([row], protocol, {}), data_indexes(data), RunFiles(store.parent / "unused"), store)
    for fit in plan.fit_jobs:
        shutil.copytree(MATR_TINY, fit.model_dir)
        (Path(fit.model_dir) / "fit.json").write_text("{}")


@pytest.mark.usefixtures("one_torch_thread")
@needs_landlock
def test_shipped_methods_give_identical_results_confined(data, tmp_path):
    protocol = one_sample_protocol(tmp_path / "p.toml")
    answers = [Prediction(s.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=s.T_cam_from_cloud) for s in SampleReader(data)]
    predictions = write_predictions(tmp_path / "answers.parquet", answers)
    matr = ("matr", "matr", json.loads((MATR_TINY / "config.json").read_text())["config"])
    rows = ["render-match", ("predictions", "predictions", {"path": str(predictions)}), matr]
    tiny_matr_store(protocol, data, tmp_path / "models", matr)
    runs = {sandboxed: run_benchmark(protocol, data, tmp_path / f"run-{sandboxed}", rows, models=tmp_path / "models", sandboxed=sandboxed).results for sandboxed in (True, False)}
    assert (runs[True]["sandbox"] == LANDLOCK).all() and (runs[False]["sandbox"] == PROCESS_ONLY).all()
    assert (runs[True]["status"] == "ok").all(), runs[True][["method", "message"]]
    assert runs[True].groupby("method")["RR"].mean()["predictions"] == 1.0  # it read its own file
    timing = [c for c in runs[True].columns if c.startswith("time_") or c == "runtime_s"]
    same = [frame.drop(columns=[*timing, "sandbox", "job"]).sort_values(["method", "sample_id"]).reset_index(drop=True) for frame in runs.values()]
    assert len(same[0]) == 6
    pd.testing.assert_frame_equal(*same)
