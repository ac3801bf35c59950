"""Where recordings go: Rerun's standard script flags, for several recordings in one call.

``rr.script_setup`` handles one global recording; dualres-viz makes one recording per episode,
so this mirrors it per recording: ``--save`` writes each recording to a part file and merges
them with ``rerun rrd merge`` into one .rrd (written to a temporary name, then renamed);
``--serve`` starts the web viewer and its gRPC server (the rerun command, bound to ``--bind``,
127.0.0.1 by default: the viewer has no authentication) and connects every recording to it;
``--connect`` and the default native viewer connect every recording to the same viewer.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import resource
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from dualres.data.cli.interrupt import interrupt_ends_the_run
from dualres.data.errors import DualresError, UsageError
from dualres.data.protocol.atomic import (
    AtomicFile,
    OutputWriteError,
    check_utf8_name,
    remove_stale_temps,
    temp_path,
    write_error,
)
from dualres.data.protocol.parallel import die_with_parent

LOOPBACK = "127.0.0.1"
ALL_INTERFACES = ("0.0.0.0", "::", "")
SERVER_START_S = 15.0  # how long the viewer server may take to listen
DISK_FULL_BYTES = 64 * 1024  # less free space than this after a failed write: a full disk
WRITER_FAILED = False  # set when a saved recording could not be written: Rerun's writer may be
# dead, and Rerun's shutdown then waits for it for ever (see cli.run)
SAVE_FLUSH_S = 30.0  # a saved recording's last flush may take this long; longer: its writer died


def _rerun_cli() -> str:
    try:
        import rerun_cli

        path = Path(rerun_cli.__file__).parent / "rerun"
        if path.exists():
            return str(path)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise UsageError("cannot find the rerun command to merge recordings; pip install rerun-sdk")
    return found


RRD_MAGIC = b"RRF"  # the first bytes of every Rerun recording file (RRF0, RRF1, RRF2)


def save_target(save: str | os.PathLike[str]) -> Path:
    """The file ``--save`` writes: a symlink is followed to the file it names (the link stays);
    an existing file is replaced only when it is a Rerun recording (or empty), so that ``--save
    README.md`` never overwrites what a user wrote. A name that is not UTF-8, a folder or a
    link loop is a :class:`UsageError` before anything is written."""
    path = Path(save)
    check_utf8_name(
        path, "--save name", what="the file name", why="Rerun writes only UTF-8 file names"
    )
    if path.is_symlink():
        target = Path(os.path.realpath(path))
        if target.is_symlink():
            raise UsageError(
                f"{path}: a symlink loop (the link leads back to itself); give the file's real path"
            )
        path = target
    if path.is_dir():
        raise UsageError(f"{path}: is a directory; --save takes a file name (out.rrd)")
    if path.is_file() and path.stat().st_size > 0:
        with open(path, "rb") as f:
            head = f.read(len(RRD_MAGIC))
        if head != RRD_MAGIC:
            raise UsageError(
                f"{path}: exists and is not a Rerun recording; --save replaces only a recording "
                "(.rrd): choose another file name, or move this file away"
            )
    return path


def check_display(args: argparse.Namespace) -> None:
    """Raise when the default (a native viewer) cannot start: say which flag to use instead."""
    if args.save or args.serve or args.connect or args.stdout:
        return
    if args.headless:
        raise UsageError(
            "--headless shows nothing on its own; add --save out.rrd to write a file "
            "(or --serve for the web viewer, --connect for a running viewer)"
        )
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise UsageError(
            "no display to open the Rerun viewer on (DISPLAY is not set); use --save out.rrd to "
            "write a file, or --serve to open the web viewer in a browser"
        )


def _disk_full(folder: Path) -> bool:
    """True when the file system of ``folder`` has less than 64 KiB left for this user."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < DISK_FULL_BYTES


def _write_errno(folder: Path, parts: list[Path]) -> int | None:
    """Why Rerun's writer most likely failed (it does not say): a full disk, or a part that
    reached the file size limit (``ulimit -f``); None when neither."""
    if _disk_full(folder):
        return errno.ENOSPC
    limit, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    sizes = [p.stat().st_size for p in parts if p.is_file()]
    if limit != resource.RLIM_INFINITY and any(size >= limit - DISK_FULL_BYTES for size in sizes):
        return errno.EFBIG
    return None


def _connect_host(bind: str) -> str:
    return LOOPBACK if bind in ALL_INTERFACES else bind


def warn_if_exposed(bind: str) -> None:
    """The viewer has no authentication: say so when it listens beyond this machine."""
    if bind not in ("127.0.0.1", "localhost", "::1"):
        print(
            f"dualres-viz: warning: --bind {bind}: the viewer and its gRPC server have no "
            "authentication; anyone who can reach this address can read every recording",
            file=sys.stderr,
        )


def _family(bind: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in bind else socket.AF_INET


def _port_free(bind: str, port: int) -> bool:
    """True when nothing listens on ``port`` of ``bind`` (this process can bind it)."""
    with socket.socket(_family(bind), socket.SOCK_STREAM) as s:
        try:
            s.bind((bind, port))
        except OSError:
            return False
    return True


def _free_port(bind: str) -> int:
    with socket.socket(_family(bind), socket.SOCK_STREAM) as s:
        s.bind((bind, 0))
        return int(s.getsockname()[1])


def choose_port(bind: str, port: int, flag: str) -> int:
    """``port`` when it is free on ``bind``, else a free port, said in a note: the viewer never
    sends to a port another process listens on (another viewer, or anything else)."""
    if _port_free(bind, port):
        return port
    chosen = _free_port(bind)
    print(
        f"dualres-viz: note: {flag} {port} is in use on {bind} (another viewer, or another "
        f"program); serving on port {chosen} instead",
        file=sys.stderr,
    )
    return chosen


def _listening_inodes(port: int) -> set[str] | None:
    """The socket inodes listening on TCP ``port`` (Linux's /proc/net/tcp*), None without."""
    inodes: set[str] = set()
    found = False
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        found = True
        for line in lines:
            fields = line.split()
            if (
                len(fields) > 9
                and fields[3] == "0A"
                and int(fields[1].rsplit(":", 1)[1], 16) == port
            ):
                inodes.add(fields[9])
    return inodes if found else None


def listens_itself(pid: int, port: int) -> bool:
    """True when the process ``pid`` holds the socket listening on ``port`` (True where the
    system does not say: the port was checked free before the server started)."""
    inodes = _listening_inodes(port)
    if inodes is None:
        return True
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return True
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:[") and link[8:-1] in inodes:
            return True
    return False


def start_server(bind: str, grpc_port: int, web_port: int) -> tuple[subprocess.Popen[bytes], str]:
    """Start ``rerun --serve-web`` bound to ``bind``; returns it and the gRPC URL to log to.

    The rerun SDK's own ``serve_grpc``/``serve_web_viewer`` (0.41) take no bind address and
    listen on every interface, so the rerun command is used; it dies with this process. It runs
    in a session of its own, so that Ctrl-C reaches this process only and the recordings are
    disconnected before the server stops. The caller picks free ports (:func:`choose_port`);
    a gRPC port that answers but is not the server's own is refused before anything is sent.
    """
    cmd = [
        _rerun_cli(),
        "--serve-web",
        "--bind",
        bind,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]
    env = {**os.environ, "RUST_LOG": "warn"}
    server = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        preexec_fn=die_with_parent,  # noqa: PLW1509 (prctl only; no lock is taken)
        start_new_session=True,
    )
    host = _connect_host(bind)
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        if server.poll() is not None:
            last = server.communicate()[1].decode(errors="replace").strip().splitlines() or [""]
            raise DualresError(
                f"--serve: the viewer server could not listen on {bind} ports {grpc_port}/"
                f"{web_port} ({last[-1] or 'it exited'}); is another viewer running there? "
                "pass --grpc-port/--web-port"
            )
        try:
            socket.create_connection((host, grpc_port), timeout=0.2).close()
        except OSError:
            time.sleep(0.1)
            continue
        if listens_itself(server.pid, grpc_port):
            break
        server.kill()
        raise DualresError(
            f"--serve: port {grpc_port} on {host} answers, but not from the viewer server this "
            "run started (another program listens there); nothing was sent — pass --grpc-port"
        )
    else:
        server.kill()
        raise DualresError(f"--serve: the viewer server did not listen within {SERVER_START_S} s")
    return server, f"rerun+http://{host}:{grpc_port}/proxy"


class Output:
    """Attaches each new recording to the sink the flags ask for; :meth:`finish` completes it."""

    def __init__(self, args: argparse.Namespace, blueprint: rrb.Blueprint) -> None:
        self.args = args
        self.blueprint = blueprint
        self.recordings: list[rr.RecordingStream] = []
        self.opened = 0  # recordings started (a dropped one included)
        self.parts: list[Path] = []
        self.url: str | None = args.url
        self.save_path = save_target(args.save) if args.save else None
        self.server: subprocess.Popen[bytes] | None = None

    def new_recording(
        self, application_id: str, recording_id: str, blueprint: rrb.Blueprint | None = None
    ) -> rr.RecordingStream:
        """A recording attached to the sink, with ``blueprint`` (default: the output's)."""
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        args, first = self.args, self.opened == 0
        bpt = self.blueprint if blueprint is None else blueprint
        self.opened += 1
        if args.stdout:
            rec.stdout(default_blueprint=bpt)
        elif args.serve:
            if first:
                args.grpc_port = choose_port(args.bind, args.grpc_port, "--grpc-port")
                args.web_port = choose_port(args.bind, args.web_port, "--web-port")
                self.server, self.url = start_server(args.bind, args.grpc_port, args.web_port)
            rec.connect_grpc(self.url, default_blueprint=bpt)
        elif args.connect:
            rec.connect_grpc(self.url, default_blueprint=bpt)
        elif self.save_path is not None:
            self.save_path.parent.mkdir(parents=True, exist_ok=True)
            if first:  # the parts of a killed run's .rrd
                remove_stale_temps(self.save_path.parent)
            part = temp_path(self.save_path.with_name(f"{self.save_path.name}.{self.opened - 1}"))
            self.parts.append(part)
            if _disk_full(self.save_path.parent):  # Rerun's save can wait for ever there
                raise self._write_failed("the file system is full")
            try:
                rec.save(part, default_blueprint=bpt)
            except RuntimeError as exc:  # Rerun's writer could not start (a full disk)
                raise self._write_failed(f"Rerun's file writer did not start: {exc}") from None
        elif first:
            rec.spawn(default_blueprint=bpt)
            self.url = "rerun+http://127.0.0.1:9876/proxy"
        else:
            rec.connect_grpc(self.url, default_blueprint=bpt)
        self.recordings.append(rec)
        return rec

    def close_recording(self, rec: rr.RecordingStream) -> None:
        """Flush a finished recording; a saved one is finalised (its footer written) here.

        Rerun writes a saved recording in a thread of its own: a write that failed there (a full
        disk) surfaces as a RuntimeError of the flush ("File-writer thread shut down
        prematurely"), as a flush that never returns (bounded by ``SAVE_FLUSH_S``), or not at
        all; so the part is also checked to exist on a device with room
        left. Either failure is one line (:class:`OutputWriteError`, exit 2)."""
        try:
            if self.save_path is None:
                rec.flush()
            else:  # a writer thread that died on a full disk never acknowledges a flush
                rec.flush(timeout_sec=SAVE_FLUSH_S)
                rec.disconnect()
        except (RuntimeError, TimeoutError) as exc:
            if self.save_path is None:
                raise
            raise self._write_failed(f"Rerun's file writer stopped: {exc}") from exc
        if self.save_path is not None:
            part = self.parts[self.recordings.index(rec)]
            if not part.is_file() or _disk_full(part.parent):
                raise self._write_failed("the recording is incomplete")

    def _write_failed(self, what: str) -> OutputWriteError:
        assert self.save_path is not None
        global WRITER_FAILED
        WRITER_FAILED = True
        cause = _write_errno(self.save_path.parent, self.parts)
        if cause is not None:
            exc = OSError(cause, os.strerror(cause))
            return write_error(exc, self.save_path, "no recording was written")
        return OutputWriteError(
            f"{self.save_path}: writing failed ({what}); no recording was written — "
            "re-run the same command"
        )

    def drop_recording(self, rec: rr.RecordingStream) -> None:
        """Leave a recording out (its log turned out damaged): a saved one's part is deleted;
        what a viewer was already sent stays there."""
        rec.flush()
        if self.save_path is not None:
            rec.disconnect()
            index = self.recordings.index(rec)
            self.parts.pop(index).unlink(missing_ok=True)
        self.recordings.remove(rec)

    def finish(self) -> None:
        if self.save_path is not None:
            self._finish_save(self.save_path)
        if self.server is not None:
            host = _connect_host(self.args.bind)
            viewer = f"http://{host}:{self.args.web_port}/?url={urllib.parse.quote(self.url or '')}"
            print(
                f"dualres-viz: serving {len(self.recordings)} recording(s) at {self.url} "
                f"(bound to {self.args.bind}); the web viewer is at {viewer} — Ctrl-C to stop",
                file=sys.stderr,
            )
            try:
                self.server.wait()
            except KeyboardInterrupt:
                interrupt_ends_the_run()  # Ctrl-C is how serving ends: exit 0, no line
            finally:
                self.stop_server()

    def stop_server(self) -> None:
        """Disconnect every recording, then stop the server: a recording still connected to a
        server that goes away makes Rerun's gRPC client log an ERROR line."""
        if self.server is not None:
            for rec in self.recordings:
                with contextlib.suppress(Exception):
                    rec.disconnect()
            self.server.terminate()
            try:
                self.server.wait(5)
            except subprocess.TimeoutExpired:
                self.server.kill()
            self.server = None

    def abort(self) -> None:
        self.stop_server()
        for part in self.parts:
            part.unlink(missing_ok=True)

    def _finish_save(self, path: Path) -> None:
        if not self.parts:
            return
        out = AtomicFile(path, mode=None)
        if len(self.parts) == 1:
            os.replace(self.parts[0], out.temp)
        else:
            cmd = [_rerun_cli(), "rrd", "merge", *map(str, self.parts), "-o", str(out.temp)]
            env = {**os.environ, "RUST_LOG": "warn"}
            done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
            self.abort()
            if done.returncode != 0:
                out.discard()
                if _disk_full(path.parent):
                    exc = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                    raise write_error(exc, path, "no recording was written")
                last = (done.stderr.strip().splitlines() or ["no output"])[-1]
                raise DualresError(f"{path}: merging the recordings failed ({last})")
        out.commit()
