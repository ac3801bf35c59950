"""Ctrl-C and SIGTERM in every dualres command (docs/cli.md, "Ctrl-C and SIGTERM").

A command's ``main`` wrapped by :func:`interruptible` answers SIGINT and SIGTERM the same way:
its worker processes are stopped, the ``with`` blocks of the run unwind (the output's lock is
released, a partial output stays where the next run finds it), one line goes to stderr naming
what was kept and the exact command that continues, and the exit status is 130 (SIGINT) or 143
(SIGTERM), as a shell reports a command its signal ended::

    dualres-export: interrupted (SIGINT); kept: the logs exported so far, in shards.partial/;
    continue with: dualres-export logs/ -o shards/

A second signal while the run unwinds ends the process at once, with the same status.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import multiprocessing
import os
import shlex
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)

Main = Callable[..., int]
"""A command's ``main(argv: Sequence[str] | None = None) -> exit status``."""
Kept = Callable[[argparse.Namespace | None], str]
"""What an interrupted run leaves for the next one, from its parsed arguments (None: they did
not parse): ``"the sidecars written so far, in annotations/"``."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; a KeyboardInterrupt, so that code which already cleans up after
    Ctrl-C (progress bars, Ray, the worker pools) does the same for SIGTERM."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_received: list[int] = []  # the signals this process got while a wrapped main ran


def _on_signal(signum: int, frame: FrameType | None) -> None:
    if _received:  # a second signal: stop now (the first is still unwinding)
        os._exit(128 + _received[0])
    _received.append(signum)
    threading.excepthook = _after_interrupt
    stop_children()
    raise Interrupted(signum)


def interrupt_ends_the_run() -> None:
    """The SIGINT just received is this run's normal end, not an interruption (``dualres-viz
    --serve`` serves until Ctrl-C): the command returns its own status and prints no line."""
    _received.clear()


def _after_interrupt(args: threading.ExceptHookArgs) -> None:
    """A helper thread's exception once the run is being stopped (a pool's manager thread finds
    its workers gone): a consequence of the stop, not news; the one line says what happened."""


def stop_children() -> None:
    """Terminate the worker processes this process started (``parallel_map``'s pool); a worker
    in the middle of an item leaves only a temporary file, which the next run removes."""
    for child in multiprocessing.active_children():
        with contextlib.suppress(OSError, ValueError, AttributeError):
            child.terminate()


def continue_command(
    prog: str, argv: Sequence[str], parser: argparse.ArgumentParser | None = None
) -> str:
    """The command that continues an interrupted run: the same arguments, and ``--resume``
    instead of ``--force`` where the command has ``--resume`` (a plain rerun of those refuses
    a started output; ``--force`` would start over)."""
    args = list(argv)
    if parser is not None and _has_option(_chosen(parser, args), "--resume"):
        args = [a for a in args if a not in ("--force", "--resume")] + ["--resume"]
    return shlex.join([prog, *args])


def _chosen(parser: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.ArgumentParser:
    """The (sub)parser ``argv`` runs: ``dualres-sim replay`` has no ``--resume`` even though
    ``dualres-sim record`` has."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for arg in argv:
                if arg in action.choices:
                    return _chosen(action.choices[arg], argv)
    return parser


def _has_option(parser: argparse.ArgumentParser, option: str) -> bool:
    if option in parser._option_string_actions:
        return True
    return any(
        _has_option(sub, option)
        for action in parser._actions
        if isinstance(action, argparse._SubParsersAction)
        for sub in action.choices.values()
    )


def kept_in(template: str, default: Callable[[argparse.Namespace], object] | None = None) -> Kept:
    """A :data:`Kept` from a sentence naming the output as ``{out}``: ``kept_in("the networks
    finished so far, in {out}/")``; ``default(args)`` is the output when no ``-o`` was given
    (eval's ``RUN/eval``); without either the output is named in words."""

    def kept(args: argparse.Namespace | None) -> str:
        out = getattr(args, "out", None)
        if out is None and args is not None and default is not None:
            with contextlib.suppress(AttributeError, TypeError):
                out = default(args)
        if out is None:
            return template.replace("{out}/", "the output folder").format(out="the output")
        return template.format(out=str(out).rstrip("/"))

    return kept


def interrupted_line(prog: str, signum: int, kept: str, command: str) -> str:
    """The one line an interrupted command prints."""
    name = signal.Signals(signum).name
    return f"{prog}: interrupted ({name}); kept: {kept}; continue with: {command}"


def interruptible(
    prog: str, build_parser: Callable[[], argparse.ArgumentParser], kept: Kept
) -> Callable[[Main], Main]:
    """Wrap a command's ``main(argv) -> exit status`` so that SIGINT and SIGTERM end it with one
    line and status 130 / 143 (module docstring). ``kept`` words what the run leaves behind.
    Outside the main thread (where no signal handler can be set) ``main`` runs as it is."""

    def wrap(main: Main) -> Main:
        @functools.wraps(main)
        def wrapped(argv: Sequence[str] | None = None) -> int:
            if threading.current_thread() is not threading.main_thread():
                return main(argv)
            given = list(sys.argv[1:] if argv is None else argv)
            code = 0
            before = {s: signal.signal(s, _on_signal) for s in SIGNALS}
            hook = threading.excepthook
            _received.clear()
            try:
                code = main(argv)
            except KeyboardInterrupt as stop:
                signum = stop.signum if isinstance(stop, Interrupted) else signal.SIGINT
                _received[:] = _received or [signum]
            except Exception:
                # The stop raised inside code that turns every error into its own (a C
                # extension's import ends "ImportError: initialization failed"): a consequence
                # of the signal, which the one line reports.
                if not _received:
                    raise
            finally:
                for s, handler in before.items():
                    signal.signal(s, handler)
                threading.excepthook = hook
            if not _received:
                return code
            signum = _received[0]
            _received.clear()
            parser = build_parser()
            print(
                interrupted_line(
                    prog,
                    signum,
                    kept(_parsed(parser, given)),
                    continue_command(prog, given, parser),
                ),
                file=sys.stderr,
                flush=True,
            )
            return 128 + signum

        return wrapped

    return wrap


def _parsed(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace | None:
    with contextlib.suppress(SystemExit), contextlib.redirect_stderr(io.StringIO()):
        return parser.parse_known_args(argv)[0]
    return None
