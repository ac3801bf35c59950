"""Real processes for the fault-injection tests: start a dualres command, kill it, read /proc."""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

BIN = Path(sys.executable).parent
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
TIMING_FIELDS = ("created_utc", "export_seconds", "export_cpu_seconds")
RUN_FIELDS = (*TIMING_FIELDS, "digest")  # the manifest's digest covers its timings


NO_MARGIN = ("--fovea-margin", "0")  # the 320x180 test logs are too small for the default 48


def command(tool: str, *args: object) -> list[str]:
    """The command line; dualres-export stores the fovea alone unless told otherwise."""
    argv = [str(BIN / tool), *map(str, args)]
    if tool == "dualres-export" and "--fovea-margin" not in argv:
        argv += NO_MARGIN
    return argv


def run(
    tool: str, *args: object, file_blocks: int | None = None, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    """Run a dualres command to its end; ``file_blocks``: ``ulimit -f`` (1 KiB blocks)."""
    preexec = None if file_blocks is None else _file_limit(file_blocks)
    return subprocess.run(
        command(tool, *args),
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout,
        preexec_fn=preexec,  # noqa: PLW1509 (setrlimit only)
        check=False,
    )


def start(tool: str, *args: object) -> subprocess.Popen[str]:
    return subprocess.Popen(
        command(tool, *args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        start_new_session=True,  # its own process group: a kill of the test's group spares it
    )


def _file_limit(blocks: int) -> Callable[[], None]:
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (blocks * 1024, blocks * 1024))

    return limit


def wait_for(condition: Callable[[], bool], proc: subprocess.Popen[str], timeout: float) -> None:
    """Poll ``condition`` every 5 ms until it holds; fail if ``proc`` ends first."""
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"the process ended (rc {proc.returncode}) first:\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"timed out after {timeout} s")
        time.sleep(0.005)


def sigkill(proc: subprocess.Popen[str]) -> None:
    """SIGKILL ``proc`` (only it, not its children) and reap it."""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    assert proc.returncode == -signal.SIGKILL


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc/*/task/*/children)."""
    out, todo = [], [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                children = (task / "children").read_text().split()
            except OSError:
                continue
            for child in map(int, children):
                out.append(child)
                todo.append(child)
    return out


def alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie waiting for its new parent to reap it is dead)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def listening(pids: Sequence[int]) -> list[str]:
    """The TCP addresses ``ip:port`` that processes ``pids`` listen on (/proc/net/tcp{,6})."""
    inodes = set()
    for pid in pids:
        for fd in Path(f"/proc/{pid}/fd").glob("*"):
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    found = []
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] != "0A" or fields[9] not in inodes:  # 0A: LISTEN
                continue
            hex_ip, hex_port = fields[1].split(":")
            raw = bytes.fromhex(hex_ip)
            # /proc stores the address as 32-bit words in host (little-endian) order
            raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
            found.append(f"{socket.inet_ntop(family, raw)}:{int(hex_port, 16)}")
    return found


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def without_timing(manifest: dict[str, Any]) -> dict[str, Any]:
    """A manifest with the fields that differ between two identical runs removed."""
    doc = json.loads(json.dumps(manifest))
    for key in RUN_FIELDS:
        doc.pop(key, None)
    for episode in doc.get("episodes", []):
        for key in TIMING_FIELDS:
            episode.pop(key, None)
    return doc


def files(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by relative path (lock files and manifests aside)."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }


def temps(root: Path) -> list[Path]:
    """Temporary files left under ``root``."""
    return [p for p in root.rglob("*.partial") if p.is_file()]
