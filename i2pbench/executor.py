"""One way to run many tasks: `map_tasks(task, items, config)` over three back ends.

- `local`: in this process, one after another;
- `process`: a pool of `workers` worker processes started with `spawn` (the one start method used
  everywhere: safe beside torch/OpenMP threads); workers ignore Ctrl-C (the parent handles it and
  terminates them) and die with their parent, even after a SIGKILL of it (Linux `PR_SET_PDEATHSIG`),
  so no worker, and then no resource tracker, outlives it;
- `ray`: Ray tasks (or one actor per worker when the tasks need per-worker state), on a private local
  Ray started with `workers` CPUs, or on the cluster at `address` (`pip install -e ".[ray]"`).

Every item yields an `Outcome`: a task's exception does not propagate, it is returned (with the worker's
traceback) for the caller to record or re-raise (`Outcome.result()`). `setup(*setup_args)` runs once in
every worker before its first task (e.g. loading a model or a converter into a module global that the
task reads); `resources(item)` gives Ray's per-task resources (e.g. `{"num_gpus": 1}`).

`driver_works=True` makes this process one of the `workers` (for tasks that may run in the caller, such as
`prepare`'s parts; never a method under test, which must stay isolated): `workers - 1` processes or Ray
workers each hold one task at a time, handed the next one as they finish (from the back end's completion
thread), and this process runs the next item itself whenever it is free. It starts working at once,
while its helpers still import their modules (about a second each), and the helpers' share is taken in
turn with its own, so the last tasks end together.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import pickle
import queue
import signal
import sys
import threading
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

from .errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("local", "process", "ray")
PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class ExecutorConfig:
    """Where tasks run.

    executor: `local` (in this process), `process` (a pool of worker processes) or `ray` (Ray tasks on a
      private local Ray, or on the cluster at `address`; needs the `ray` extra); `auto` (the default) is
      `ray` with an address, else `process` with more than one worker, else `local`.
    workers: worker processes (`process`), or CPUs of the private local Ray (`ray` without `address`).
    address: Ray only: the address of a running cluster (`ray start --head` prints it; `auto` joins the one
      started on this machine); outputs must then live on a file system every node sees.
    """

    executor: Literal["auto", "local", "process", "ray"] = "auto"
    workers: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.executor == "auto":  # resolved here: `executor` is always one of EXECUTORS afterwards
            object.__setattr__(self, "executor", "ray" if self.address else "process" if self.workers > 1 else "local")
        if self.executor not in EXECUTORS:
            raise ConfigError(f"executor must be auto or one of {EXECUTORS}, got {self.executor!r}")
        if self.workers < 1:
            raise ConfigError(f"workers must be at least 1, got {self.workers}")
        if self.address is not None and self.executor != "ray":
            raise ConfigError(f"address {self.address!r} is a Ray cluster address: it needs executor = 'ray'")


class RemoteTraceback(Exception):
    """The traceback of a task's exception in the worker that ran it (the `__cause__` of the re-raise)."""

    def __str__(self) -> str:
        return self.args[0]


@dataclass
class Outcome(Generic[T, R]):
    """What one task gave: its value, or the exception it raised and that exception's traceback text."""

    index: int
    item: T
    value: R | None = None
    exception: BaseException | None = None
    traceback: str = ""

    @property
    def ok(self) -> bool:
        return self.exception is None

    def result(self) -> R:
        """The value; re-raises the task's exception (chained to the worker's traceback) when it failed."""
        if self.exception is not None:
            raise self.exception from RemoteTraceback(self.traceback)
        return self.value  # type: ignore[return-value]


def _guarded(task: Callable[[T], R], item: T) -> tuple[Any, BaseException | None, str]:
    """(value, None, "") or (None, exception, traceback); an exception that cannot be pickled back is
    replaced by a RuntimeError with its text."""
    try:
        return task(item), None, ""
    except Exception as exc:
        text = traceback.format_exc()
        try:
            pickle.dumps(exc)
        except Exception:
            exc = RuntimeError(f"{type(exc).__name__}: {exc}")
        return None, exc, text


def die_with_parent(parent: int) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux); exit now if it already has."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(1)


def _worker_init(parent: int, setup: Callable[..., None] | None, setup_args: tuple) -> None:
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if setup is not None:
        setup(*setup_args)


def _local(task, items: Sequence, setup, setup_args) -> Iterator[Outcome]:
    if setup is not None:
        setup(*setup_args)
    for k, item in enumerate(items):
        yield Outcome(k, item, *_guarded(task, item))


class _Feed:
    """The items not handed out yet, shared by this process and the back end's completion threads."""

    def __init__(self, items: Sequence):
        self._items = iter(enumerate(items))
        self._lock = threading.Lock()

    def take(self) -> tuple[int, Any] | None:
        with self._lock:
            return next(self._items, None)

    def close(self) -> None:
        """Hand out nothing more (a stopped run: no completion may start another task)."""
        with self._lock:
            self._items = iter(())


Finished = Callable[[tuple[Any, BaseException | None, str]], None]


def _shared_with_driver(task, items: Sequence, helpers: int, submit: Callable[[int, Any, Finished], None], setup, setup_args, ordered: bool) -> Iterator[Outcome]:
    """`items` run by `helpers` workers of a back end and by this process (see the module docstring).
    `submit(k, item, finished)` starts item k on a free helper and has `finished(result)` called (from any
    thread) when it ends; a dispatching thread here then hands that helper the next item, so no back-end
    thread submits work itself."""
    feed, done, freed = _Feed(items), queue.SimpleQueue(), queue.SimpleQueue()

    def start_next() -> None:
        taken = feed.take()
        if taken is not None:
            k, item = taken
            try:
                submit(k, item, lambda result: (done.put(Outcome(k, item, *result)), freed.put(True)))
            except Exception as exc:  # e.g. an item Ray cannot pickle: its outcome, and the helper stays free
                done.put(Outcome(k, item, None, exc, traceback.format_exc()))
                freed.put(True)

    def dispatch() -> None:
        while freed.get():
            start_next()

    dispatcher = threading.Thread(target=dispatch, name="driver-works-dispatch", daemon=True)
    dispatcher.start()
    ready: dict[int, Outcome] = {}
    next_index = 0
    try:
        first = feed.take()  # this process's first item, taken before the helpers (still starting) get theirs
        for _ in range(helpers):
            freed.put(True)
        if setup is not None:
            setup(*setup_args)
        k, item = first
        ready[k] = Outcome(k, item, *_guarded(task, item))
        while next_index < len(items):
            while not done.empty():
                outcome = done.get()
                ready[outcome.index] = outcome
            emit = [k for k in ready if not ordered or k == next_index]
            while ordered and next_index + len(emit) in ready:
                emit.append(next_index + len(emit))
            for k in emit:
                next_index += 1
                yield ready.pop(k)
            if next_index == len(items):
                break
            taken = feed.take()
            if taken is not None:
                k, item = taken
                ready[k] = Outcome(k, item, *_guarded(task, item))
            elif not emit:
                outcome = done.get()  # this process has nothing left to run: wait for a helper
                ready[outcome.index] = outcome
    finally:
        feed.close()
        freed.put(False)
        dispatcher.join()


def _process(task, items: Sequence, workers: int, setup, setup_args, ordered: bool, driver_works: bool = False) -> Iterator[Outcome]:
    context = multiprocessing.get_context("spawn")
    helpers = min(workers - 1, len(items) - 1) if driver_works else min(workers, len(items))
    if helpers == 0:
        yield from _local(task, items, setup, setup_args)
        return
    pool = context.Pool(helpers, initializer=_worker_init, initargs=(os.getpid(), setup, setup_args))
    try:
        if driver_works:

            def submit(k: int, item: Any, finished: Finished) -> None:
                pool.apply_async(_guarded, (task, item), callback=finished, error_callback=lambda exc: finished((None, exc, "")))

            yield from _shared_with_driver(task, items, helpers, submit, setup, setup_args, ordered)
        elif ordered:  # in item order, at most 2 x workers in flight (results of later items wait in memory)
            pending: deque = deque()
            todo = iter(enumerate(items))
            for k, item in todo:
                pending.append((k, item, pool.apply_async(_guarded, (task, item))))
                if len(pending) >= 2 * workers:
                    break
            while pending:
                k, item, handle = pending.popleft()
                yield Outcome(k, item, *handle.get())
                for k2, item2 in todo:
                    pending.append((k2, item2, pool.apply_async(_guarded, (task, item2))))
                    break
        else:
            for k, (value, exc, text) in pool.imap_unordered(_indexed, [(k, task, item) for k, item in enumerate(items)]):
                yield Outcome(k, items[k], value, exc, text)
    finally:  # every outcome is in (or the run stopped): nothing is left for a worker to finish
        pool.terminate()
        pool.join()


def _indexed(job: tuple[int, Callable, Any]) -> tuple[int, tuple]:
    k, task, item = job
    return k, _guarded(task, item)


def _ray_result(future) -> tuple[Any, BaseException | None, str]:
    """The (value, exception, traceback) of a finished Ray task's future (`_indexed`'s, or a Ray error)."""
    try:
        return future.result()[1]
    except Exception as exc:  # the task never ran to its end (its worker died, Ray stopped)
        return None, exc, traceback.format_exc()


def _ray_shared(ray, task, items: Sequence, config: ExecutorConfig, setup, setup_args, ordered: bool, resources) -> Iterator[Outcome]:
    """`driver_works` on Ray: `workers - 1` Ray workers (actors when there is a `setup`) beside this process."""
    helpers = min(config.workers - 1, len(items) - 1)
    if helpers == 0:
        yield from _local(task, items, setup, setup_args)
        return
    actors = [ray.remote(_RayWorker).remote(setup, setup_args) for _ in range(helpers)] if setup is not None else []
    free: queue.SimpleQueue = queue.SimpleQueue()
    for actor in actors:
        free.put(actor)
    remote = ray.remote(_indexed)

    def submit(k: int, item: Any, finished: Finished) -> None:
        if actors:
            actor = free.get()
            ref = actor.run.remote(k, task, item)
        else:
            actor, ref = None, remote.options(**(resources(item) if resources else {})).remote((k, task, item))

        def ended(future) -> None:
            if actor is not None:
                free.put(actor)
            finished(_ray_result(future))

        ref.future().add_done_callback(ended)

    try:
        yield from _shared_with_driver(task, items, helpers, submit, setup, setup_args, ordered)
    finally:
        for actor in actors:
            ray.kill(actor)


def _ray(task, items: Sequence, config: ExecutorConfig, setup, setup_args, ordered: bool, resources, driver_works: bool = False) -> Iterator[Outcome]:
    ray = ensure_ray(config)
    if driver_works:
        yield from _ray_shared(ray, task, items, config, setup, setup_args, ordered, resources)
        return
    if setup is not None:  # per-worker state: one actor per worker, each set up once
        actor = ray.remote(_RayWorker)
        actors = [actor.remote(setup, setup_args) for _ in range(min(config.workers, len(items)))]
        pool = ray.util.ActorPool(actors)
        mapped = (pool.map if ordered else pool.map_unordered)(lambda a, job: a.run.remote(*job), [(k, task, item) for k, item in enumerate(items)])
        try:
            for k, outcome in mapped:
                yield Outcome(k, items[k], *outcome)
        finally:  # also when the caller stops early: no task goes on running (or writing) behind its back
            for a in actors:
                ray.kill(a)
        return
    remote = ray.remote(_indexed)
    refs = [remote.options(**(resources(item) if resources else {})).remote((k, task, item)) for k, item in enumerate(items)]
    if ordered:
        for ref in refs:
            k, outcome = ray.get(ref)
            yield Outcome(k, items[k], *outcome)
        return
    while refs:
        done, refs = ray.wait(refs, num_returns=1)
        k, outcome = ray.get(done[0])
        yield Outcome(k, items[k], *outcome)


class _RayWorker:
    """A Ray actor holding per-worker state made by `setup`."""

    def __init__(self, setup: Callable[..., None], setup_args: tuple):
        setup(*setup_args)

    def run(self, k: int, task: Callable, item: Any) -> tuple[int, tuple]:
        return k, _guarded(task, item)


def ensure_ray(config: ExecutorConfig):
    """The `ray` module, initialised once per process: the cluster at `config.address`, or a private local
    Ray with `config.workers` CPUs whose workers import what this process imports (same sys.path)."""
    try:
        import ray
    except ImportError:
        raise ConfigError('executor "ray" needs Ray: pip install -e ".[ray]" (or pip install "ray>=2.9")') from None
    if not ray.is_initialized():
        if config.address:
            ray.init(address=config.address, log_to_driver=False)
        else:
            env = {"PYTHONPATH": os.pathsep.join(os.path.abspath(p) for p in sys.path if p)}
            ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    return ray


def map_tasks(
    task: Callable[[T], R],
    items: Iterable[T],
    config: ExecutorConfig = ExecutorConfig(),
    setup: Callable[..., None] | None = None,
    setup_args: tuple = (),
    ordered: bool = False,
    resources: Callable[[T], dict[str, float]] | None = None,
    driver_works: bool = False,
) -> Iterator[Outcome[T, R]]:
    """An `Outcome` for every item, on the configured back end: in item order with `ordered` (as each
    finishes otherwise). `task`, `setup` and the items must be picklable (module-level) for `process` and
    `ray`; with `driver_works` this process is one of the workers. See the module docstring."""
    items = list(items)
    if not items:
        return
    if config.executor == "local":
        yield from _local(task, items, setup, setup_args)
    elif config.executor == "process":
        yield from _process(task, items, config.workers, setup, setup_args, ordered, driver_works)
    else:
        yield from _ray(task, items, config, setup, setup_args, ordered, resources, driver_works)
