"""Running a method where it can reach nothing but what a method may see.

A method (its `fit` and its `predict`) runs in a **worker process** that never holds a `Sample`, the
runner's objects, the data root or the RUN folder:
- workers are forked from a **zygote**, a fresh interpreter started with a minimal `argv`, an environment
  without any variable that names the data root or the RUN folder, a scratch working directory outside
  RUN, and the libraries the method modules import already imported (`zygote_preload`: a worker starts
  in milliseconds; the method's own modules are imported by the worker, inside its sandbox);
- each worker first enters its sandbox (`i2pbench.sandbox`: Landlock, resource limits) before any method
  code runs, then works in its own scratch folder; a trained model is copied in (hard links where
  possible) and `fit` writes into a scratch model folder that the runner mirrors into the model store;
  `fit` asks the runner for each training sample over the socket (it never gets a path);
- `predict` gets `view_fields` (the image, the cloud, intrinsics, segments, the depth only when the
  method declares it) and the prior over a socket; a fragment's cloud is sent once and cached by the
  worker for the next samples of that fragment;
- the worker ignores Ctrl-C (the user's interrupt stops the runner, which kills it) and dies with its
  zygote, which dies with the runner (Linux `PR_SET_PDEATHSIG`); a `SystemExit`, `KeyboardInterrupt` or
  any exception inside the method is a failure of that call, a worker that dies or exceeds the time
  limit is killed and replaced.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib
import multiprocessing
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Iterable, Sequence
from multiprocessing.connection import Connection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import from_mapping
from .executor import die_with_parent
from .predictions import Prediction
from .sandbox import Policy, SandboxLimits, enter, limit_note, make_policy

CLOUD_FIELDS = ("points", "colors", "seg3d")


class MethodFailure(Exception):
    """A method call failed in its worker: `kind` is `method_error` or `timeout`."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


# ---------------------------------------------------------------- the worker side


class PipedSamples:
    """The training samples of a `fit` in its worker: sized, indexable and re-iterable like the runner's
    `TrainSamples`; each sample is asked of the runner over the worker's socket (also from DataLoader
    processes forked by the method: one request at a time)."""

    def __init__(self, conn: Connection, count: int):
        self.conn, self.count = conn, count
        self.lock = multiprocessing.get_context("fork").Lock()

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, k: int) -> Any:
        if not 0 <= k < self.count:
            raise IndexError(f"training sample {k} of {self.count}")
        with self.lock:
            self.conn.send(("sample", k))
            return self.conn.recv()

    def __iter__(self):
        return (self[k] for k in range(self.count))


class _Worker:
    """The loop of one forked worker: enter the sandbox, load the method, then answer fit/predict requests."""

    def __init__(self, conn: Connection):
        self.conn = conn
        self.method: Any = None
        self.cloud_key: str | None = None
        self.cloud: dict[str, Any] = {}
        self.limits = SandboxLimits()

    def serve(self) -> None:
        while True:
            try:
                request = self.conn.recv()
            except EOFError:
                return
            if request[0] == "stop":
                return
            try:
                start = time.perf_counter()
                value = getattr(self, f"_{request[0]}")(*request[1:])
                self.conn.send(("ok", value, time.perf_counter() - start))
            except BaseException as exc:  # SystemExit and KeyboardInterrupt inside a method are its failures
                note, retire = limit_note(exc, self.limits)
                self.conn.send(("failed", f"{type(exc).__name__}: {exc}{note}", traceback.format_exc(), retire))
                if retire:
                    return

    def _confine(self, policy: Policy) -> None:
        enter(policy)
        self.limits = policy.limits

    def _load(self, spec: dict[str, Any], device: str, model_dir: str | None) -> None:
        module, _, qualname = spec["class"].partition(":")
        cls = getattr(importlib.import_module(module), qualname)
        self.method = cls(from_mapping(cls.Config, spec["config"], f"config of method '{spec['name']}'"), device=device)
        if model_dir is not None:
            self.method.load(Path(model_dir))

    def _fit(self, count: int, fit_config: Any, workdir: str) -> None:
        self.method.fit(PipedSamples(self.conn, count), fit_config, Path(workdir))

    def _predict(self, fields: dict[str, Any], cloud_key: str, cloud: dict[str, Any] | None, prior: np.ndarray) -> dict[str, Any]:
        from .method import SampleView, synchronize

        if cloud is not None:
            self.cloud_key, self.cloud = cloud_key, cloud
        elif cloud_key != self.cloud_key:
            raise RuntimeError("worker has no cloud for this sample (protocol error)")
        prediction = self.method.predict(SampleView({**fields, **self.cloud}), prior)
        synchronize(self.method.device)
        if not isinstance(prediction, Prediction):
            raise TypeError(f"predict returned {type(prediction).__name__}, expected an i2pbench.method.Prediction")
        return prediction.__dict__


def _zygote_main(control_fd: int, preload: list[str]) -> None:
    """The zygote: preload libraries, then fork a worker for every socket the runner sends."""
    die_with_parent(os.getppid())
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # children are reaped by the kernel
    for module in preload:
        try:
            importlib.import_module(module)
        except Exception:  # a library that fails to import fails in the method's worker, with the message
            pass
    control = socket.socket(fileno=control_fd)
    while True:
        try:
            message, fds, _, _ = socket.recv_fds(control, 4096, 1)
        except OSError:
            return
        if not message:
            return
        scratch = message.decode()
        pid = os.fork()
        if pid == 0:
            control.close()
            zygote = os.getppid()
            die_with_parent(zygote)
            os.chdir(scratch)
            conn = Connection(fds[0])
            conn.send(os.getpid())
            _Worker(conn).serve()
            os._exit(0)
        os.close(fds[0])


# ---------------------------------------------------------------- the runner side


def _imported_names(files: Iterable[Path]) -> set[str]:
    names: set[str] = set()
    for file in files:
        for node in ast.walk(ast.parse(file.read_text(), str(file))):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module)
    return names


def zygote_preload(method_modules: Iterable[str]) -> tuple[str, ...]:
    """What the zygote imports before forking workers: the modules that the (already imported) method
    modules import from the Python installation or from i2pbench, never a module of a method's own
    package (`i2pbench.methods`, or a plug-in's top-level package): their code runs in the worker, in
    its sandbox."""
    installed = tuple(os.path.realpath(p) + os.sep for p in {sys.prefix, sys.base_prefix})
    names: set[str] = set()
    own = set()
    for name in method_modules:
        module = sys.modules[name]
        package = module.__package__ or ""
        folders = getattr(module, "__path__", None) or (sys.modules[package].__path__ if package not in ("", "i2pbench.methods") else None)
        files = [p for folder in folders for p in Path(folder).rglob("*.py")] if folders else [Path(module.__file__)]  # its package's modules
        names |= _imported_names(files)
        own.add("i2pbench.methods" if name.startswith("i2pbench.") else name.split(".")[0])

    def trusted(name: str) -> bool:
        if any(name == o or name.startswith(o + ".") for o in own) or name not in sys.modules:
            return False
        origin = getattr(sys.modules[name], "__file__", None)
        return name.split(".")[0] == "i2pbench" or (origin is not None and os.path.realpath(origin).startswith(installed))

    return tuple(sorted(n for n in names if trusted(n)))


def clean_environment(hidden: Iterable[str | os.PathLike]) -> dict[str, str]:
    """This process's environment without any variable whose value names one of the `hidden` paths."""
    needles = [str(Path(p).resolve()) for p in hidden] + [str(p) for p in hidden]
    return {k: v for k, v in os.environ.items() if not any(n and n in v for n in needles)}


class Zygote:
    """The process isolated workers are forked from (see the module docstring); started on first use."""

    def __init__(self, preload: Iterable[str], hidden: Iterable[str | os.PathLike]):
        self.scratch = Path(tempfile.mkdtemp(prefix="i2pbench-sandbox-"))
        parent_end, child_end = socket.socketpair()
        env = clean_environment(hidden)
        env["PYTHONPATH"] = os.pathsep.join(os.path.abspath(p) for p in sys.path if p)
        code = f"from i2pbench.isolation import _zygote_main; _zygote_main({child_end.fileno()}, {sorted(set(preload))!r})"
        self.process = subprocess.Popen([sys.executable, "-c", code], cwd=self.scratch, env=env, pass_fds=[child_end.fileno()], stdin=subprocess.DEVNULL)
        child_end.close()
        self.control = parent_end
        self.lock = threading.Lock()

    def fork(self) -> tuple[Connection, int, Path]:
        """A new worker: its connection, its pid and its scratch folder (with an empty `tmp`, its private
        folder)."""
        folder = Path(tempfile.mkdtemp(prefix="worker-", dir=self.scratch))
        (folder / "tmp").mkdir()
        ours, theirs = socket.socketpair()
        with self.lock:
            socket.send_fds(self.control, [str(folder).encode()], [theirs.fileno()])
        theirs.close()
        conn = Connection(ours.detach())
        if not conn.poll(60):
            raise RuntimeError("the isolation zygote did not start a worker within 60 s")
        return conn, conn.recv(), folder

    def close(self) -> None:
        self.control.close()
        try:
            self.process.wait(5)
        except subprocess.TimeoutExpired:
            self.process.kill()
        shutil.rmtree(self.scratch, ignore_errors=True)


def copy_tree(source: Path, target: Path) -> None:
    """Mirror the files of `source` into `target` (hard links when on one file system, else copies)."""
    for path in source.rglob("*"):
        if path.is_file():
            dest = target / path.relative_to(source)
            dest.parent.mkdir(parents=True, exist_ok=True)
            if dest.exists():
                if os.path.samefile(path, dest):
                    continue
                dest.unlink()
            try:
                os.link(path, dest)
            except OSError:
                shutil.copy2(path, dest)


def cloud_key(fields: dict[str, Any]) -> str:
    """A fingerprint of a sample's cloud (points, colours, segments), to send each fragment's cloud once."""
    digest = hashlib.blake2b(digest_size=16)
    for name in CLOUD_FIELDS:
        value = fields.get(name)
        digest.update(b"-" if value is None else np.ascontiguousarray(value).tobytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class Confinement:
    """How a row's workers are sandboxed: the level (`i2pbench.sandbox`), the protocol's limits, the
    paths they must not reach (data roots, RUN, model store), what they read beyond the Python
    installation (the method's modules and declared files) and the files they write beyond their own."""

    level: str
    limits: SandboxLimits = SandboxLimits()
    hidden: tuple[str, ...] = ()
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    def policy(self, folder: Path, reads: Sequence[Path] = (), writes: Sequence[Path] = ()) -> Policy:
        """The policy of a worker whose scratch folder is `folder` (a declared file to write that does
        not exist yet is created empty, so that it can be granted)."""
        for path in self.writes:
            Path(path).touch()
        return make_policy(self.level, self.limits, self.hidden, [*self.reads, *map(str, reads)], [*self.writes, *map(str, writes)], folder / "tmp")


class IsolatedMethod:
    """A method row living in a forked worker: `fit` and `predict` are sent to it (see the module docstring)."""

    def __init__(self, zygote: Zygote, spec: dict[str, Any], device: str, model_dir: str | None, confinement: Confinement):
        self.zygote, self.spec, self.device, self.model_dir, self.confinement = zygote, spec, device, model_dir, confinement
        self.conn: Connection | None = None
        self.pid = 0
        self.folder: Path | None = None
        self.sent_cloud: str | None = None
        self.fresh = True  # no predict answered yet by this worker: the next one is its warm-up
        self.load_error: MethodFailure | None = None  # the method could not be built or loaded: every call fails so

    def _fork(self) -> Path:
        self.conn, self.pid, self.folder = self.zygote.fork()
        self.sent_cloud, self.fresh = None, True
        return self.folder

    def _start(self) -> None:
        if self.load_error is not None:
            raise self.load_error
        model = None
        folder = self._fork()
        if self.model_dir is not None:
            model = folder / "model"
            copy_tree(Path(self.model_dir), model)
        try:
            self._call(("confine", self.confinement.policy(folder, reads=[model] if model else [])), timeout=None)
            self._call(("load", self.spec, self.device, None if model is None else str(model)), timeout=None)
        except MethodFailure as exc:
            self.kill()
            self.load_error = MethodFailure(exc.kind, f"building or loading the method failed: {exc}")
            raise self.load_error from None

    def _call(self, request: tuple, timeout: float | None, samples: Sequence | None = None) -> tuple[Any, float]:
        """Send a request and wait for its answer, meanwhile answering the worker's requests for
        training `samples` (during `fit`)."""
        assert self.conn is not None
        self.conn.send(request)
        while True:
            if not self.conn.poll(timeout):
                self.kill()
                raise MethodFailure("timeout", f"no answer within the time limit of {timeout:g} s")
            try:
                reply = self.conn.recv()
            except EOFError:
                self.kill()
                limits = self.confinement.limits.described()
                raise MethodFailure("method_error", "the method's worker process died" + (f" (the sandbox's limits: {limits})" if limits else "")) from None
            if reply[0] != "sample" or samples is None:
                break
            k = reply[1]
            self.conn.send(samples[k] if isinstance(k, int) and 0 <= k < len(samples) else None)
        if reply[0] == "ok" and len(reply) == 3:
            return reply[1], reply[2]
        failed = reply[0] == "failed" and len(reply) == 4
        if not failed or reply[3]:  # a garbled answer, or a limit hit that it cannot recover from
            self.kill()
        raise MethodFailure("method_error", str(reply[1]) if failed else f"the worker answered {str(reply[0])[:40]!r}, not a result")

    def predict(self, fields: dict[str, Any], prior: np.ndarray, time_limit_s: float) -> tuple[Prediction, float]:
        """The method's prediction for one view (as `view_fields`) and the worker's seconds in `predict`."""
        if self.conn is None:
            self._start()
        key = cloud_key(fields)
        cloud = None if key == self.sent_cloud else {name: fields[name] for name in CLOUD_FIELDS}
        rest = {k: v for k, v in fields.items() if k not in CLOUD_FIELDS}
        value, seconds = self._call(("predict", rest, key, cloud, prior), time_limit_s)
        self.sent_cloud = key
        return Prediction(**value), seconds

    def fit(self, samples: Sequence, fit_config: Any, model_store: Path, sync_every_s: float = 2.0) -> None:
        """Train on `samples` (sent to the worker one by one as it asks) in the worker's scratch model
        folder, starting from what the store holds (resume), and mirror that folder into `model_store`
        while it trains and when it is done."""
        folder = self._fork()
        scratch_model = folder / "model"
        scratch_model.mkdir()
        copy_tree(model_store, scratch_model)
        reads = []
        if fit_config.init_from is not None:  # the start model, copied in: the worker never sees the store
            copy_tree(Path(fit_config.init_from), folder / "init")
            fit_config = dataclasses.replace(fit_config, init_from=folder / "init")
            reads.append(folder / "init")
        self._call(("confine", self.confinement.policy(folder, reads=reads, writes=[scratch_model])), timeout=None)
        self._call(("load", self.spec, self.device, None), timeout=None)
        done = threading.Event()

        def mirror() -> None:
            while not done.wait(sync_every_s):
                copy_tree(scratch_model, model_store)

        syncer = threading.Thread(target=mirror, daemon=True)
        syncer.start()
        try:
            self._call(("fit", len(samples), fit_config, str(scratch_model)), timeout=None, samples=samples)
        finally:
            done.set()
            syncer.join()
            copy_tree(scratch_model, model_store)

    def kill(self) -> None:
        """Stop the worker now and remove its scratch folder (a later call starts a fresh one)."""
        if self.pid:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.conn is not None:
            self.conn.close()
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
        self.conn, self.pid, self.folder = None, 0, None

    def close(self) -> None:
        """Ask the worker to stop, then make sure it has."""
        if self.conn is not None:
            try:
                self.conn.send(("stop",))
            except OSError:
                pass
        self.kill()
