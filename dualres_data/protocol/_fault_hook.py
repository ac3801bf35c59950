"""The output protocol's fault hook: count a run's filesystem steps, fail at the N-th one.

Off unless ``DUALRES_FAULT_AT`` or ``DUALRES_FAULT_TRACE`` is set (then :func:`install` adds a
``sys.addaudithook`` when :mod:`dualres.data.protocol.atomic` is imported); a run without them takes no
step through this module. A *step* is one filesystem operation that changes something under
``DUALRES_FAULT_ROOT`` (default: everywhere):

- ``open``: a file opened for writing (``open``/``os.open`` with a writing mode or flag);
- ``write``: one ``write`` call on a file of :class:`~dualres.data.protocol.atomic.AtomicFile`;
- ``fsync``: the protocol's fsyncs (a temporary file before its rename, a directory after);
- ``rename`` (``os.rename``/``os.replace``), ``unlink`` (``os.remove``/``os.unlink``),
  ``mkdir``, ``rmdir`` and ``rmtree`` (one step for a whole ``shutil.rmtree``).

``DUALRES_FAULT_AT=N`` kills the process with SIGKILL just before its N-th step (1-based);
``DUALRES_FAULT_AT=N:enospc`` makes that step raise ``OSError(ENOSPC)`` instead, as a full disk
does. ``DUALRES_FAULT_TRACE=FILE`` appends one line per step, ``N kind path``, to FILE (the test
counts a clean run's steps with it). Files written by native code (pyarrow's shards, Rerun's
``.rrd``, torch's zip writer by name) are not seen step by step; their ``open`` through the
protocol and their rename are. Each process counts its own steps (run with ``-j 1``); while the
hook is on, :func:`~dualres.data.protocol.parallel.parallel_map` runs one thread, not several.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from typing import IO, Any, TypeVar, cast

FAULT_AT = "DUALRES_FAULT_AT"
FAULT_TRACE = "DUALRES_FAULT_TRACE"
FAULT_ROOT = "DUALRES_FAULT_ROOT"

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
_EVENTS = {
    "os.rename": "rename",
    "os.remove": "unlink",
    "os.mkdir": "mkdir",
    "os.rmdir": "rmdir",
    "shutil.rmtree": "rmtree",
}


class _Hook:
    def __init__(self, at: int | None, enospc: bool, trace: str | None, root: str | None) -> None:
        self.at = at
        self.enospc = enospc
        self.root = os.path.realpath(root) if root else None
        self.count = 0
        self.trace_fd = (
            None if not trace else os.open(trace, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        )

    def step(self, kind: str, path: object) -> None:
        name = _name(path)
        if name is None or (self.root is not None and not _under(name, self.root)):
            return
        self.count += 1
        if self.trace_fd is not None:
            os.write(self.trace_fd, f"{self.count} {kind} {name!r}\n".encode())
        if self.count != self.at:
            return
        if self.enospc:
            self.at = None  # one failure, as a disk that is full for the step that fails
            raise OSError(errno.ENOSPC, "No space left on device (injected)", name)
        os.kill(os.getpid(), signal.SIGKILL)

    def audit(self, event: str, args: tuple[object, ...]) -> None:
        if event == "open":
            path, mode, flags = args
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or (
                mode is None and isinstance(flags, int) and flags & _WRITE_FLAGS
            )
            if writing:
                self.step("open", path)
        elif event in _EVENTS:
            exists = isinstance(args[0], str | bytes | os.PathLike) and os.path.isdir(args[0])
            if event == "os.mkdir" and exists:
                return  # mkdir(exist_ok=True) of a folder that exists: no step
            if len(args) > 1 and event != "shutil.rmtree" and args[-1] not in (None, -1):
                return  # relative to a directory fd: inside a shutil.rmtree, counted once
            self.step(_EVENTS[event], args[0])


def _name(path: object) -> str | None:
    if isinstance(path, int):
        return None  # an fd: the file was counted when it was opened
    if isinstance(path, os.PathLike):
        path = os.fspath(path)
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    return os.path.abspath(path) if isinstance(path, str) else None


def _under(name: str, root: str) -> bool:
    real = os.path.realpath(os.path.dirname(name))
    return real == root or real.startswith(root + os.sep)


_HOOK: _Hook | None = None
F = TypeVar("F", bound=IO[bytes])


def install() -> None:
    """Add the audit hook when the environment asks for it (once per process)."""
    global _HOOK
    at, trace = os.environ.get(FAULT_AT), os.environ.get(FAULT_TRACE)
    if _HOOK is not None or not (at or trace):
        return
    number, _, kind = (at or "").partition(":")
    _HOOK = _Hook(
        int(number) if number else None, kind == "enospc", trace, os.environ.get(FAULT_ROOT)
    )
    sys.addaudithook(_HOOK.audit)


def active() -> bool:
    """Whether this process counts its steps (then its I/O runs on one thread, so that step N
    is the same step in every run)."""
    return _HOOK is not None


def step(kind: str, path: object) -> None:
    """One step the audit events do not show (``write``, ``fsync``); nothing when off."""
    if _HOOK is not None:
        _HOOK.step(kind, path)


class _CountedFile:
    """A file whose every ``write`` is a step (only while the hook is on)."""

    def __init__(self, file: IO[bytes], path: object) -> None:
        self._file = file
        self._path = path

    def write(self, data: bytes) -> int:
        step("write", self._path)
        return int(self._file.write(data))

    def __getattr__(self, name: str) -> Any:  # Any: whatever the wrapped file's attribute is
        return getattr(self._file, name)

    def __enter__(self) -> _CountedFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._file.close()


def counted(file: F, path: object) -> F:
    """``file`` itself when the hook is off, else a wrapper that counts its writes (and passes
    every other attribute through, so it stands in for the file)."""
    return file if _HOOK is None else cast(F, _CountedFile(file, path))
