"""One map over a local process pool or Ray, used by annotate and export.

:func:`parallel_map` runs ``fn(item)`` for every item and returns the results in order; a
:class:`~dualres.data.errors.DualresError` raised by ``fn`` comes back in place of its result, so
a caller can gather every log's problem. Engines:

- ``jobs == 1``: in this process (``threads > 1``: on that many threads, for work whose I/O
  waits release the GIL);
- ``"local"``: a forkserver process pool. Each worker dies with the run that started it: the
  pool initializer asks the kernel for SIGKILL when the worker's parent dies
  (``prctl(PR_SET_PDEATHSIG)``) and watches the run's own pid (the forkserver sits between
  them), so a killed run leaves no worker writing into its output;
- ``"ray"``: one Ray task per item (``RAY_ADDRESS`` or a local instance started here and shut
  down at the end); on an interrupt or an error the tasks still running are cancelled.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import select
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from types import ModuleType
from typing import TypeVar, cast

from ..errors import DualresError, UsageError
from . import _fault_hook

ENGINES = ("local", "ray")
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

T = TypeVar("T")
R = TypeVar("R")


def check_engine(engine: str) -> None:
    """Refuse an engine :func:`parallel_map` does not have (callers check before any work)."""
    if engine not in ENGINES:
        raise UsageError(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")


# -- workers that die with their parent -------------------------------------------------------
def die_with_parent(run_pid: int | None = None) -> None:
    """Make this process exit when its parent dies, and when process ``run_pid`` dies.

    Linux only (elsewhere a no-op). Safe to call in a pool initializer or a ``preexec_fn``.
    """
    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the prctl took effect
        os._exit(1)
    if run_pid is not None and run_pid != parent:
        threading.Thread(target=_watch, args=(run_pid,), daemon=True, name="watch-run").start()


def _watch(pid: int) -> None:
    """Exit this process as soon as process ``pid`` is gone."""
    try:
        fd = os.pidfd_open(pid)
    except OSError:  # gone already, or no pidfd (Linux < 5.3): poll instead
        while True:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass
            time.sleep(0.5)
    select.select([fd], [], [])
    os._exit(1)


def _init_worker(run_pid: int, initializer: Callable[[], None] | None) -> None:
    die_with_parent(run_pid)
    if initializer is not None:
        initializer()


# -- the map ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class WorkerSetup:
    """How each worker process of the ``"local"`` engine starts (``jobs > 1``)."""

    preload: Sequence[str] = ()  # modules the forkserver imports once; workers fork from it
    # already importing them
    initializer: Callable[[], None] | None = None  # runs once in each worker process


def parallel_map(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    jobs: int,
    engine: str = "local",
    threads: int = 1,
    workers: WorkerSetup | None = None,
    on_result: Callable[[int, R | DualresError], None] | None = None,
    label: Callable[[T], str] = str,
) -> list[R | DualresError]:
    """``[fn(item) for item in items]`` on ``jobs`` workers (see the module docstring).

    ``workers``: the preloaded modules and initializer of the local worker processes;
    ``on_result(index, result)`` is called in this process as each item finishes (progress
    bars). A worker that dies (killed, out of memory) raises a DualresError naming the item
    (``label(item)``).
    """
    check_engine(engine)
    setup = workers or WorkerSetup()
    results: list[R | DualresError | None] = [None] * len(items)  # each filled in by done()

    def done(i: int, result: R | DualresError) -> None:
        results[i] = result
        if on_result is not None:
            on_result(i, result)

    jobs = max(1, min(jobs, len(items)))
    if _fault_hook.active():
        threads = 1  # the fault hook numbers the steps: one order in every run
    if engine == "ray":
        _map_ray(fn, items, jobs, done)
    elif jobs == 1 and threads <= 1:
        for i, item in enumerate(items):
            done(i, _call(fn, item))
    elif jobs == 1:
        with ThreadPoolExecutor(max_workers=threads) as threads_pool:
            _drain(threads_pool, fn, items, done, label)
    else:
        context = get_context("forkserver")
        context.set_forkserver_preload([__name__, *setup.preload])
        with ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=context,
            initializer=_init_worker,
            initargs=(os.getpid(), setup.initializer),
        ) as pool:
            _drain(pool, fn, items, done, label)
    return cast(list[R | DualresError], results)


def _call(fn: Callable[[T], R], item: T) -> R | DualresError:
    try:
        return fn(item)
    except DualresError as exc:
        return exc


def _drain(
    pool: ProcessPoolExecutor | ThreadPoolExecutor,
    fn: Callable[[T], R],
    items: Sequence[T],
    done: Callable[[int, R | DualresError], None],
    label: Callable[[T], str],
) -> None:
    pending: dict[Future[R | DualresError], int] = {
        pool.submit(_call, fn, item): i for i, item in enumerate(items)
    }
    try:
        while pending:
            finished, _ = wait_futures(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                i = pending.pop(future)
                try:
                    done(i, future.result())
                except BrokenProcessPool as exc:
                    raise DualresError(
                        f"{label(items[i])}: a worker process died while working on it (killed, or out "
                        "of memory?); re-run the same command to resume, with fewer --jobs if "
                        "memory is short"
                    ) from exc
    except BaseException:
        for future in pending:
            future.cancel()
        raise


# -- Ray --------------------------------------------------------------------------------------
def import_ray() -> ModuleType:
    """Import Ray, or say how to install it."""
    try:
        import ray
    except ImportError:
        raise UsageError(
            "--engine ray needs Ray, which is not installed: pip install 'dualres[ray]'"
        ) from None
    return ray


@contextlib.contextmanager
def ray_session(engine: str, jobs: int) -> Iterator[None]:
    """With ``engine="ray"``: Ray for the block (``RAY_ADDRESS``, else a local instance of
    ``jobs`` CPUs); one started here is shut down at the end. Otherwise nothing."""
    if engine != "ray":
        yield
        return
    ray = import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        if os.environ.get("RAY_ADDRESS"):
            ray.init(log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, jobs), include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        if started_here and ray.is_initialized():
            ray.shutdown()


def _map_ray(
    fn: Callable[[T], R],
    items: Sequence[T],
    jobs: int,
    done: Callable[[int, R | DualresError], None],
) -> None:
    ray = import_ray()
    with ray_session("ray", jobs):
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        pending = {remote.remote(fn, item): i for i, item in enumerate(items)}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    done(pending.pop(ref), ray.get(ref))
        finally:
            for ref in pending:  # an interrupt or an error: stop what is still running
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
