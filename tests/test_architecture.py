"""The house rules: plug-ins are discovered (drop-in modules, entry points), predictions are scored many
times without calling the method again, one executor with three back ends gives the same results,
workers never outlive their parent, domain errors print one line and bugs print a traceback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import i2pbench
from i2pbench.cli import app
from i2pbench.convert import CONVERTERS
from i2pbench.errors import PluginError
from i2pbench.evaluate import EvalConfig
from i2pbench.executor import ExecutorConfig, map_tasks
from i2pbench.method import METHODS
from i2pbench.protocol import load_protocol
from i2pbench.runfiles import RunFiles
from i2pbench.runner import run_benchmark, score_run
from i2pbench.segment import SEGMENTERS
from i2pbench.synth import LAYOUTS

from test_runner import counted, protocol_file, write_toy

REPO = Path(i2pbench.__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_toy(tmp_path_factory.mktemp("data"))


# ---------------------------------------------------------------- plug-ins are discovered


def forget(registry) -> None:
    """Make a registry scan its package again (its imports and its reading of the sources)."""
    registry._builtin = registry._declared = None


@pytest.fixture()
def dropped_in(request):
    """Write a module into one of the installed plug-in folders (removed afterwards) and forget the registry's scan."""
    written: list[Path] = []

    def drop(folder: str, text: str, registry) -> str:
        name = f"zz_dropin_{uuid.uuid4().hex[:8]}"
        path = REPO / folder / f"{name}.py"
        path.write_text(textwrap.dedent(text))
        written.append(path)
        forget(registry)
        request.addfinalizer(lambda: forget(registry))
        return name

    yield drop
    for path in written:
        path.unlink(missing_ok=True)


def test_a_dropped_in_method_module_runs_with_no_other_edit(dropped_in, data, tmp_path):
    label = f"mine-{uuid.uuid4().hex[:6]}"
    dropped_in("methods", f'''
        import numpy as np
        from i2pbench.method import Method, Prediction

        class Mine(Method):
            name = "{label}"

            def predict(self, view, prior):
                return Prediction(view.sample_id, np.zeros((0, 2)), np.zeros((0, 3)), T_cam_from_cloud=prior)
        ''', METHODS)
    assert label in METHODS.names()
    path = protocol_file(tmp_path / "p.toml")
    done = CliRunner().invoke(app, ["run", "--protocol", str(path), "--methods", label, "--data", str(data), "--out", str(tmp_path / "run"), "--no-progress"])
    assert done.exit_code == 0, done.output
    results = pd.read_parquet(tmp_path / "run" / "results.parquet")
    assert set(results["method"]) == {label} and (results["status"] == "ok").all() and results["isolated"].all()


def test_a_dropped_in_dataset_module_gets_its_prepare_command_and_synth_layout(dropped_in, tmp_path):
    name = f"toyfolder-{uuid.uuid4().hex[:6]}"
    dropped_in("datasets", f'''
        """A toy dataset: a folder of scenes whose frames the converter renders from i2pbench.toy."""
        from dataclasses import dataclass
        from pathlib import Path

        import numpy as np

        from i2pbench.convert import Converter, FrameRef
        from i2pbench.frames import RGBDFrame
        from i2pbench.geometry import invert
        from i2pbench.synth.layout import SynthLayout
        from i2pbench.toy import toy_sample


        @dataclass(frozen=True)
        class ToyOptions:
            """frames: frames per scene."""

            frames: int = 2


        class ToyFolder(Converter):
            name = "{name}"
            Options = ToyOptions

            def discover_scenes(self):
                return sorted(p.name for p in self.raw_root.iterdir() if p.is_dir())

            def scene_sequences(self, scene):
                return ["seq-01"]

            def frame_refs(self, scene, sequence):
                return [FrameRef(scene, sequence, k, {{"image": str(self.raw_root / scene)}}) for k in range(self.options.frames)]

            def load_frame(self, ref):
                s = toy_sample(0, width=160, height=120)
                return RGBDFrame(ref.sequence, ref.frame, s.image, s.depth_m, s.intrinsics, invert(s.T_cam_from_cloud), dict(ref.files))

            def split_of(self, scene, sequence):
                return "test"


        class ToyLayout(SynthLayout):
            name = "{name}"

            def write_scene(self, rawdir, index, frames, rng, config):
                (Path(rawdir) / f"scene{{index}}").mkdir()
                return {{"name": f"scene{{index}}"}}
        ''', CONVERTERS)
    forget(LAYOUTS)
    assert name in CONVERTERS.names() and name in LAYOUTS.names()
    assert CONVERTERS.listing()[name] == "A toy dataset: a folder of scenes whose frames the converter renders from i2pbench.toy."
    runner = CliRunner()
    synth = runner.invoke(app, ["synth", str(tmp_path / "raw"), "--layout", name, "--scenes", "1", "--frames", "2"])
    assert synth.exit_code == 0, synth.output
    helped = runner.invoke(app, ["prepare", name, "--help"])
    assert helped.exit_code == 0 and "--frames" in helped.output and "frames per scene" in helped.output
    done = runner.invoke(app, ["prepare", name, "--raw", str(tmp_path / "raw"), "--out", str(tmp_path / "data"), "--frames", "3", "--quiet", "--pairing", "single"])
    assert done.exit_code == 0, done.output
    assert "3 samples written" in done.output
    forget(LAYOUTS)


@pytest.mark.parametrize("registry", [METHODS, CONVERTERS, LAYOUTS, SEGMENTERS], ids=lambda r: r.kind)
def test_reading_the_sources_finds_the_plugins_that_importing_finds(registry):
    assert registry.base.__name__ == registry.base_name  # the base class its path names
    declared, imported = registry.declared(), registry.builtin()
    assert sorted(declared) == sorted(imported) and len(imported) >= 3
    assert {name: plugin.module for name, plugin in declared.items()} == {name: cls.__module__ for name, cls in imported.items()}
    assert list(registry.listing()) == registry.names()


def _fake_distribution(root: Path, group: str, entry: str, module: str, code: str) -> None:
    """An installed distribution (a package and its .dist-info with one entry point) under `root`."""
    (root / f"{module}.py").write_text(textwrap.dedent(code))
    info = root / f"{module}-0.1.dist-info"  # the name part of the folder's stem ends at its first dash
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n{entry}\n")


def test_entry_point_plugins_of_an_outside_distribution_are_found(tmp_path, monkeypatch):
    module = f"outside_{uuid.uuid4().hex[:6]}"
    _fake_distribution(tmp_path, "i2pbench.methods", f"outside-method = {module}:Outside", module, '''
        from i2pbench.method import Method

        class Outside(Method):
            name = "outside-method"
        ''')
    seg_module = f"{module}_seg"
    _fake_distribution(tmp_path, "i2pbench.segmenters", f"halves = {seg_module}:Halves", seg_module, '''
        from dataclasses import dataclass
        import numpy as np
        from i2pbench.segment import Segmenter

        @dataclass(frozen=True)
        class HalvesConfig:
            pass

        class Halves(Segmenter):
            name = "halves"
            Config = HalvesConfig

            def _segment(self, image, files):
                labels = np.ones(image.shape[:2], np.int64)
                labels[:, image.shape[1] // 2 :] = 2
                return labels
        ''')
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "outside-method" in METHODS.names() and METHODS.get("outside-method").__module__ == module
    assert METHODS.listing()["outside-method"] == f"from {module}:Outside"  # listed without importing it
    labels = SEGMENTERS.get("halves")().segment(np.zeros((4, 6, 3), np.uint8))
    assert labels.tolist() == [[1, 1, 1, 2, 2, 2]] * 4
    with pytest.raises(PluginError, match="unknown method 'nothing-like-it'; known: .*outside-method"):
        METHODS.get("nothing-like-it")


def test_a_shipped_protocol_name_wins_over_a_folder_of_that_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo").mkdir()
    assert load_protocol("demo").name == "demo"
    (tmp_path / "mine.toml").write_text(protocol_file(tmp_path / "x.toml").read_text())
    assert load_protocol("mine.toml").name == "toy"


# ---------------------------------------------------------------- predict once, score many


def test_rescoring_changes_rr_without_calling_the_method(data, tmp_path):
    counter = tmp_path / "calls"
    protocol = load_protocol(protocol_file(tmp_path / "p.toml", rotation=5.0, translation=0.1))
    first = run_benchmark(protocol, data, tmp_path / "run", ["counting"], {"counting": {"counter": str(counter)}})
    assert counted(counter) == 6 and first.results["RR"].mean() == 0.0  # 5 deg and 10 cm off: RMSE over the cloud > 5 cm
    files = RunFiles((tmp_path / "run").resolve())
    loose, summary = score_run(files, EvalConfig(rr_threshold=1.0, bootstrap_samples=0))
    assert counted(counter) == 6 and loose["RR"].mean() == 1.0
    assert summary["methods"]["counting"]["cells"]["A"]["overall"]["RR"] == 1.0 and "1.0 m" in summary["definitions"]["RR"]
    stored = pd.read_parquet(files.results)
    assert stored["rr_threshold"].unique().tolist() == [1.0]
    cli = CliRunner().invoke(app, ["score", str(tmp_path / "run"), "--rr-threshold", "0.001", "--out", str(tmp_path / "strict")])
    assert cli.exit_code == 0, cli.output
    assert pd.read_parquet(tmp_path / "strict" / "results.parquet")["RR"].sum() == 0 and counted(counter) == 6
    again = run_benchmark(protocol, data, tmp_path / "run", ["counting"], {"counting": {"counter": str(counter)}})
    assert again.jobs_run == 0 and counted(counter) == 6  # a rerun of `run` re-scores with the protocol's own settings
    pd.testing.assert_series_equal(again.results["RR"], first.results["RR"])


def test_poses_are_cached_per_pnp_setting(data, tmp_path):
    protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
    run_benchmark(protocol, data, tmp_path / "run", ["oracle"])
    files = RunFiles((tmp_path / "run").resolve())
    caches = sorted(p.name for p in files.jobs.glob("*/poses-*.parquet"))
    assert len(caches) == 2  # one per job, for the reference setting
    score_run(files, EvalConfig(rr_threshold=0.2, bootstrap_samples=0))
    assert sorted(p.name for p in files.jobs.glob("*/poses-*.parquet")) == caches  # a threshold reuses them
    score_run(files, EvalConfig(pnp_setting="fast", bootstrap_samples=0))
    assert len(list(files.jobs.glob("*/poses-*.parquet"))) == 4  # another PnP setting estimates again


# ---------------------------------------------------------------- one executor, three back ends


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is not allowed")
    return x * x


@pytest.mark.parametrize("executor", ["local", "process", "ray"])
def test_every_back_end_returns_failures_as_outcomes(executor):
    if executor == "ray":
        pytest.importorskip("ray")
    outcomes = list(map_tasks(_square_or_fail, range(5), ExecutorConfig(executor, 2), ordered=True))
    assert [o.index for o in outcomes] == [0, 1, 2, 3, 4]
    assert [o.value for o in outcomes if o.ok] == [0, 1, 4, 16]
    failed = outcomes[3]
    assert not failed.ok and isinstance(failed.exception, ValueError) and "three is not allowed" in failed.traceback
    with pytest.raises(ValueError, match="three"):
        failed.result()


_SET_UP: dict[str, str] = {}


def _remember(tag: str) -> None:
    _SET_UP["tag"] = tag


def _pid_and_tag_after_a_while(x: int) -> tuple[int, int, str]:
    if x == 5:
        raise ValueError("five is not allowed")
    time.sleep(0.3)
    return x, os.getpid(), _SET_UP.get("tag", "")


@pytest.mark.parametrize("executor", ["process", "ray"])
@pytest.mark.parametrize("ordered", [True, False], ids=["ordered", "unordered"])
def test_the_driver_works_beside_its_helpers(executor, ordered):
    """With driver_works, 2 workers are this process and one helper: both run items (this process its
    first), each after the setup, every item once (in item order when ordered), failures as outcomes."""
    if executor == "ray":
        pytest.importorskip("ray")
    _SET_UP.clear()
    outcomes = list(map_tasks(_pid_and_tag_after_a_while, range(10), ExecutorConfig(executor, 2), setup=_remember, setup_args=("ready",), ordered=ordered, driver_works=True))
    indices = [o.index for o in outcomes]
    assert indices == list(range(10)) if ordered else sorted(indices) == list(range(10))
    values = {o.index: o.value for o in outcomes if o.ok}
    assert sorted(values) == [0, 1, 2, 3, 4, 6, 7, 8, 9] and all(v[0] == k and v[2] == "ready" for k, v in values.items())
    pids = {v[1] for v in values.values()}
    assert values[0][1] == os.getpid() and len(pids) == 2
    failed = next(o for o in outcomes if o.index == 5)
    assert isinstance(failed.exception, ValueError) and "five is not allowed" in failed.traceback


@pytest.mark.parametrize("executor", ["process", "ray"])
def test_an_item_a_helper_cannot_take_is_a_failed_outcome_and_the_rest_run(executor):
    """Item 1 goes to the helper (this process takes item 0 first); a lock cannot be pickled to it: a
    failed outcome (Ray refuses it at submission, the pool when it sends it), and nothing waits for it."""
    if executor == "ray":
        pytest.importorskip("ray")
    items = [1, threading.Lock(), 3, 4, 5, 6, 7, 8]
    outcomes = list(map_tasks(_value_after_a_while, items, ExecutorConfig(executor, 2), ordered=True, driver_works=True))
    assert [o.index for o in outcomes] == list(range(8))
    assert [o.value for o in outcomes if o.index != 1] == [1, 3, 4, 5, 6, 7, 8]
    assert not outcomes[1].ok and "pickle" in f"{outcomes[1].exception} {outcomes[1].traceback}".lower()


def _value_after_a_while(x):
    time.sleep(0.2)
    return x


def test_the_driver_alone_when_one_worker_is_asked_for():
    outcomes = list(map_tasks(_pid_and_tag_after_a_while, range(3), ExecutorConfig("process", 1), setup=_remember, setup_args=("alone",), driver_works=True))
    assert [o.value[1:] for o in outcomes] == [(os.getpid(), "alone")] * 3


@pytest.mark.e2e
def test_process_and_ray_runs_equal_the_local_run(data, tmp_path):
    pytest.importorskip("ray")
    protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
    metrics = ["method", "cell", "sample_id", "IR", "RR", "RMSE", "RRE", "RTE", "status", "n_corr"]
    runs = {kind: run_benchmark(protocol, data, tmp_path / kind, ["identity-prior", "oracle", "render-match"], executor=ExecutorConfig(kind, 2)).results for kind in ("local", "process", "ray")}
    for kind in ("process", "ray"):
        pd.testing.assert_frame_equal(runs["local"][metrics], runs[kind][metrics])


PARENT = """
import sys, time
from i2pbench.executor import ExecutorConfig, map_tasks

def sleep_then(x):
    time.sleep(60)
    return x

if __name__ == "__main__":
    for outcome in map_tasks(sleep_then, range(4), ExecutorConfig("process", 2)):
        pass
"""


def _descendants_with(marker: str) -> list[int]:
    """Pids of processes (other than this one) whose environment holds `marker`."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if marker.encode() in (entry / "environ").read_bytes():
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_die_with_a_sigkilled_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    marker = f"I2PBENCH_TEST_MARKER={uuid.uuid4().hex}"
    env = {**os.environ, marker.split("=")[0]: marker.split("=")[1]}
    parent = subprocess.Popen([sys.executable, str(script)], env=env)
    deadline = time.time() + 60
    while time.time() < deadline and len(_descendants_with(marker)) < 3:  # the parent and its two workers
        time.sleep(0.2)
    assert len(_descendants_with(marker)) >= 3, "the workers did not start"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 20
    while time.time() < deadline and _descendants_with(marker):
        time.sleep(0.2)
    assert _descendants_with(marker) == []  # no worker, no resource tracker


# ---------------------------------------------------------------- errors: one line for bad input, a traceback for a bug


def test_bad_input_is_one_line_and_a_bug_is_a_traceback(data, tmp_path, monkeypatch):
    runner = CliRunner()
    missing = runner.invoke(app, ["run", "--protocol", "demo", "--methods", "identity-prior", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r")])
    assert missing.exit_code == 1 and missing.output.count("\n") == 1 and "nowhere" in missing.output
    assert missing.exception is None or isinstance(missing.exception, SystemExit)

    def broken(*args, **kwargs):
        raise KeyError("a bug in the suite")

    monkeypatch.setattr("i2pbench.runner.make_plan", broken)
    bug = runner.invoke(app, ["run", "--protocol", str(protocol_file(tmp_path / "p.toml")), "--methods", "identity-prior", "--data", str(data), "--out", str(tmp_path / "r")])
    assert isinstance(bug.exception, KeyError)  # not turned into a one-line "error:" exit


def test_a_bug_in_fit_is_recorded_with_its_traceback_and_the_run_goes_on(data, tmp_path, caplog):
    from i2pbench.method import Method

    class BuggyFit(Method):
        name = "buggy-fit"
        needs_training = True

        def fit(self, train_samples, config, workdir):
            {}["missing key"]

    METHODS.register(BuggyFit)
    try:
        protocol = load_protocol(protocol_file(tmp_path / "p.toml"))
        result = run_benchmark(protocol, data, tmp_path / "run", ["buggy-fit", "identity-prior"], isolated=False)
    finally:
        METHODS.unregister("buggy-fit")
    assert len(result.fits_failed) == 2 and all("KeyError" in m for m in result.fits_failed.values())
    rows = result.results
    assert (rows.loc[rows["method"] == "buggy-fit", "status"] == "method_error").all()
    assert rows.loc[rows["method"] == "buggy-fit", "message"].str.contains("training failed: KeyError").all()
    assert (rows.loc[rows["method"] == "identity-prior", "status"] == "ok").all()
    assert "Traceback" in caplog.text and "missing key" in caplog.text
    json.dumps(result.summary)
