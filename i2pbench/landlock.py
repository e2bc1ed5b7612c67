"""Confining a process with the Linux kernel's Landlock LSM (direct system calls through ctypes).

`confine(read_only, read_write)` restricts the calling process (and every process it forks later) for
good: files and folders outside the two lists cannot be opened, listed, written, executed or created;
where the kernel's Landlock ABI offers it, no TCP port can be bound or connected to (ABI >= 4), and no
signal or abstract UNIX socket reaches a process outside the sandbox (ABI >= 6). Files opened before
the call stay usable. `landlock_abi()` is 0 on a kernel without Landlock (or with it disabled).

The PyPI package `landlock` covers file-system rules only (no network rules, no scoping), so the few
system calls are made here.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import sys
from collections.abc import Iterable
from pathlib import Path

_CREATE_RULESET, _ADD_RULE, _RESTRICT_SELF = 444, 445, 446  # the same numbers on every architecture
_CREATE_RULESET_VERSION = 1 << 0
_RULE_PATH_BENEATH = 1
_PR_SET_NO_NEW_PRIVS = 38

# file-system access rights (include/uapi/linux/landlock.h) and the ABI that introduced each
_FS_RIGHTS = {
    "execute": (1 << 0, 1), "write_file": (1 << 1, 1), "read_file": (1 << 2, 1), "read_dir": (1 << 3, 1),
    "remove_dir": (1 << 4, 1), "remove_file": (1 << 5, 1), "make_char": (1 << 6, 1), "make_dir": (1 << 7, 1),
    "make_reg": (1 << 8, 1), "make_sock": (1 << 9, 1), "make_fifo": (1 << 10, 1), "make_block": (1 << 11, 1),
    "make_sym": (1 << 12, 1), "refer": (1 << 13, 2), "truncate": (1 << 14, 3), "ioctl_dev": (1 << 15, 5),
}  # fmt: skip
_FILE_RIGHTS = ("execute", "write_file", "read_file", "truncate", "ioctl_dev")  # the rights a rule on a file may hold
_READ_RIGHTS = ("execute", "read_file", "read_dir")
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1  # ABI >= 4
_SCOPE_ABSTRACT_UNIX_SOCKET, _SCOPE_SIGNAL = 1 << 0, 1 << 1  # ABI >= 6
NET_ABI, SCOPE_ABI = 4, 6


class LandlockError(OSError):
    """The process could not be confined (the kernel refused a Landlock call)."""


class _RulesetAttr(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64), ("handled_access_net", ctypes.c_uint64), ("scoped", ctypes.c_uint64)]


class _PathBeneathAttr(ctypes.Structure):
    _pack_ = 1  # the kernel's struct is packed: 12 bytes
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


@functools.cache
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _syscall(number: int, *args) -> int:
    result = _libc().syscall(ctypes.c_long(number), *args)
    if result < 0:
        err = ctypes.get_errno()
        raise LandlockError(err, f"Landlock system call {number} failed: {os.strerror(err)}")
    return result


@functools.cache
def landlock_abi() -> int:
    """The kernel's Landlock ABI version, 0 where Landlock is missing or disabled."""
    if sys.platform != "linux":
        return 0
    try:
        return _syscall(_CREATE_RULESET, None, ctypes.c_size_t(0), ctypes.c_uint32(_CREATE_RULESET_VERSION))
    except LandlockError:
        return 0


def _rights(names: Iterable[str], abi: int) -> int:
    return sum(bit for name, (bit, since) in _FS_RIGHTS.items() if name in names and since <= abi)


def _add_path(ruleset: int, path: Path, rights: int, abi: int) -> None:
    fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
    try:
        if not os.path.isdir(path):
            rights &= _rights(_FILE_RIGHTS, abi)
        attr = _PathBeneathAttr(rights, fd)
        _syscall(_ADD_RULE, ctypes.c_int(ruleset), ctypes.c_int(_RULE_PATH_BENEATH), ctypes.byref(attr), ctypes.c_uint32(0))
    finally:
        os.close(fd)


def confine(read_only: Iterable[str | os.PathLike], read_write: Iterable[str | os.PathLike], abi: int | None = None) -> int:
    """Restrict this process for good to reading (and executing) `read_only` and to everything under
    `read_write`; no TCP bind/connect and no signals or abstract UNIX sockets out of the sandbox where the
    ABI offers them. Paths that do not exist are skipped. Must be called while the process has one thread
    (Landlock restricts the calling thread and what it starts later). Returns the ABI used."""
    abi = landlock_abi() if abi is None else abi
    if abi < 1:
        raise LandlockError(0, "this kernel has no Landlock: the process cannot be confined")
    handled = _rights(_FS_RIGHTS, abi)
    attr = _RulesetAttr(handled, _NET_BIND_TCP | _NET_CONNECT_TCP if abi >= NET_ABI else 0, _SCOPE_ABSTRACT_UNIX_SOCKET | _SCOPE_SIGNAL if abi >= SCOPE_ABI else 0)
    size = ctypes.sizeof(ctypes.c_uint64) * (3 if abi >= SCOPE_ABI else 2 if abi >= NET_ABI else 1)
    ruleset = _syscall(_CREATE_RULESET, ctypes.byref(attr), ctypes.c_size_t(size), ctypes.c_uint32(0))
    try:
        for paths, rights in ((read_only, _rights(_READ_RIGHTS, abi)), (read_write, handled)):
            for path in paths:
                if os.path.exists(path):
                    _add_path(ruleset, Path(path), rights, abi)
        if _libc().prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
            raise LandlockError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
        _syscall(_RESTRICT_SELF, ctypes.c_int(ruleset), ctypes.c_uint32(0))
    finally:
        os.close(ruleset)
    return abi
