"""What a method worker may reach, and entering that sandbox (`enter`) before any method code runs.

A worker is confined (`i2pbench.landlock`) to reading the Python installation, the system's shared
libraries and the few machine-description files the numeric libraries read (`SYSTEM_READS`), its
method's own package, its model folder and the files its method declares (`Method.sandbox_reads`), its
own `/proc/<pid>`; and to writing its private folder (working directory, `TMPDIR` and `HOME`) and
`/dev/shm` (POSIX semaphores and torch's shared memory). A granted folder that holds a hidden path (the
data root, the RUN folder, the model store) is granted child by child around it. On top: resource limits
(`SandboxLimits`, a protocol's `[sandbox]` table) that the method cannot raise again.

Levels a result row records: `landlock` (confined), `process-only` (an isolated worker on a kernel
without Landlock), `in-process` (`--in-process` debugging runs and the oracle).
"""

from __future__ import annotations

import dataclasses
import errno
import os
import resource
import signal
import sys
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from .landlock import confine, landlock_abi

LANDLOCK, PROCESS_ONLY, IN_PROCESS = "landlock", "process-only", "in-process"
SANDBOX_LEVELS = (IN_PROCESS, PROCESS_ONLY, LANDLOCK)  # least protected first
SYSTEM_READS = (
    "/usr", "/lib", "/lib64", "/etc/ld.so.cache", "/etc/localtime", "/etc/mime.types",  # shared libraries; time zone; mimetypes at import
    "/proc/cpuinfo", "/proc/meminfo", "/sys/devices/system/cpu", "/sys/devices/system/node",  # CPU features and counts (torch, OpenBLAS)
    "/dev/null", "/dev/zero", "/dev/urandom",
)  # fmt: skip
SHARED_WRITES = ("/dev/null", "/dev/shm")


@dataclass(frozen=True)
class SandboxLimits:
    """A protocol's `[sandbox]` resource limits per method worker (0 = none): address space in MiB
    (RLIMIT_AS: it counts what the preloaded libraries map, about 2-3 GiB with torch), CPU seconds over
    the worker's life (RLIMIT_CPU; a worker serves the consecutive jobs of one row, model and prior level,
    and is replaced after a call that crosses it), open files (RLIMIT_NOFILE)."""

    memory_mb: int = 0
    cpu_s: int = 0
    open_files: int = 0

    def __post_init__(self) -> None:
        if min(self.memory_mb, self.cpu_s, self.open_files) < 0:
            raise ValueError(f"[sandbox] limits must be >= 0 (0 = no limit), got {self}")

    def described(self) -> str:
        """The limits that are set, as the protocol names them (`memory_mb = 512, cpu_s = 30`), or ''."""
        return ", ".join(f"{f.name} = {getattr(self, f.name)}" for f in dataclasses.fields(self) if getattr(self, f.name))


class CPULimitExceeded(Exception):
    """The worker used up its CPU seconds (RLIMIT_CPU's SIGXCPU)."""


def sandbox_level(isolated: bool, sandboxed: bool = True) -> str:
    """The level a run's method rows get on this machine: in-process unless `isolated`; Landlock when
    `sandboxed` and the kernel has it."""
    if not isolated:
        return IN_PROCESS
    return LANDLOCK if sandboxed and landlock_abi() >= 1 else PROCESS_ONLY


def python_reads() -> list[str]:
    """The Python installation: prefixes (a virtual environment's and its base's) and the interpreter."""
    return sorted({sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix, os.path.dirname(os.path.realpath(sys.executable))})


def module_reads(modules: Iterable[str]) -> list[str]:
    """Where the (imported) `modules` and their parent packages live: a package's folders, a lone
    module's folder (it is imported from there)."""
    out = set()
    for name in modules:
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            module = sys.modules.get(".".join(parts[:k]))
            if module is None:
                continue
            if getattr(module, "__path__", None):
                out.update(str(p) for p in module.__path__)
            elif getattr(module, "__file__", None):
                out.add(os.path.dirname(os.path.abspath(module.__file__)))
    return sorted(out)


def around_hidden(paths: Iterable[str | os.PathLike], hidden: Iterable[str | os.PathLike]) -> list[str]:
    """`paths` without the `hidden` ones: a path at or inside a hidden path is dropped, a folder holding
    one is replaced by its other children (recursively)."""
    secret = [Path(h).resolve() for h in hidden]
    out: list[str] = []
    for raw in paths:
        path = Path(raw).resolve()
        if not path.exists() or any(path.is_relative_to(h) for h in secret):
            continue
        if any(h.is_relative_to(path) for h in secret):
            out += around_hidden(sorted(path.iterdir()), secret)
        else:
            out.append(str(path))
    return out


@dataclass(frozen=True)
class Policy:
    """What one worker may reach (sent to it before its method is imported): read-only paths, writable
    paths, its private folder, its limits and whether Landlock confines it."""

    read_only: tuple[str, ...]
    read_write: tuple[str, ...]
    private: str
    limits: SandboxLimits
    landlock: bool


def make_policy(level: str, limits: SandboxLimits, hidden: Iterable[str], reads: Iterable[str], writes: Iterable[str], private: Path) -> Policy:
    """A worker's policy: `reads` (its modules, model, declared files) beside the Python installation and
    `SYSTEM_READS`, `writes` beside its private folder and `SHARED_WRITES`, all kept clear of `hidden`."""
    hidden = list(hidden)
    read_only = around_hidden([*python_reads(), *SYSTEM_READS, *reads], hidden)
    read_write = around_hidden([str(private), *SHARED_WRITES, *writes], hidden)
    return Policy(tuple(read_only), tuple(read_write), str(private), limits, level == LANDLOCK)


def _on_cpu_limit(signum, frame) -> None:
    raise CPULimitExceeded("CPU time limit reached")


def enter(policy: Policy) -> None:
    """Enter the sandbox for good (in a freshly forked, single-threaded worker): private folder as the
    working directory, `TMPDIR` and `HOME`; resource limits (soft = hard, so they cannot be raised
    again); then Landlock with this process's own `/proc/<pid>` added."""
    os.chdir(policy.private)
    os.environ["TMPDIR"] = os.environ["HOME"] = policy.private
    tempfile.tempdir = policy.private
    limits = policy.limits
    for which, value in ((resource.RLIMIT_AS, limits.memory_mb * 2**20), (resource.RLIMIT_NOFILE, limits.open_files)):
        if value:
            resource.setrlimit(which, (value, value))
    if limits.cpu_s:
        signal.signal(signal.SIGXCPU, _on_cpu_limit)
        resource.setrlimit(resource.RLIMIT_CPU, (limits.cpu_s, limits.cpu_s + 5))  # SIGXCPU, then SIGKILL 5 s later
    if policy.landlock:
        confine([*policy.read_only, f"/proc/{os.getpid()}"], policy.read_write)


def limit_note(exc: BaseException, limits: SandboxLimits) -> tuple[str, bool]:
    """(the name of the limit `exc` hit, as a note for the failure message, or ''; whether the worker
    must be replaced)."""
    if isinstance(exc, CPULimitExceeded):
        return f" (the sandbox's CPU limit: cpu_s = {limits.cpu_s}, RLIMIT_CPU)", True
    if limits.memory_mb and (isinstance(exc, MemoryError) or "can't allocate memory" in str(exc)):
        return f" (the sandbox's memory limit: memory_mb = {limits.memory_mb}, RLIMIT_AS)", False
    if limits.open_files and isinstance(exc, OSError) and exc.errno == errno.EMFILE:
        return f" (the sandbox's open-file limit: open_files = {limits.open_files}, RLIMIT_NOFILE)", False
    return "", False
