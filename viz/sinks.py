"""Where recordings go: Rerun's standard script flags, for several recordings in one call.

``rr.script_setup`` handles one global recording; dualres-viz makes one recording per episode,
so this mirrors it per recording: ``--save`` writes each recording to a part file and merges
them with ``rerun rrd merge`` into one .rrd (written to a temporary name, then renamed);
``--serve`` serves the first and lets the others connect to it; ``--connect`` and the default
native viewer connect every recording to the same viewer.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from dualres_data.errors import DualresError, UsageError

PARTIAL_SUFFIX = ".partial"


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


class Output:
    """Attaches each new recording to the sink the flags ask for; :meth:`finish` completes it."""

    def __init__(self, args: argparse.Namespace, blueprint: rrb.Blueprint) -> None:
        self.args = args
        self.blueprint = blueprint
        self.recordings: list[rr.RecordingStream] = []
        self.parts: list[Path] = []
        self.url: str | None = args.url
        self.save_path = Path(args.save) if args.save else None

    def new_recording(self, application_id: str, recording_id: str) -> rr.RecordingStream:
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        args, bpt, first = self.args, self.blueprint, not self.recordings
        if args.stdout:
            rec.stdout(default_blueprint=bpt)
        elif args.serve:
            if first:
                self.url = rec.serve_grpc(default_blueprint=bpt)
                rr.serve_web_viewer(open_browser=True, connect_to=self.url)
            else:
                rec.connect_grpc(self.url, default_blueprint=bpt)
        elif args.connect:
            rec.connect_grpc(self.url, default_blueprint=bpt)
        elif self.save_path is not None:
            self.save_path.parent.mkdir(parents=True, exist_ok=True)
            part = self.save_path.with_name(
                f"{self.save_path.name}.{len(self.parts)}{PARTIAL_SUFFIX}"
            )
            self.parts.append(part)
            rec.save(part, default_blueprint=bpt)
        elif first:
            rec.spawn(default_blueprint=bpt)
            self.url = "rerun+http://127.0.0.1:9876/proxy"
        else:
            rec.connect_grpc(self.url, default_blueprint=bpt)
        self.recordings.append(rec)
        return rec

    def close_recording(self, rec: rr.RecordingStream) -> None:
        """Flush a finished recording; a saved one is finalised (its footer written) here."""
        rec.flush()
        if self.save_path is not None:
            rec.disconnect()

    def finish(self) -> None:
        if self.save_path is not None:
            self._finish_save(self.save_path)
        if self.args.serve and self.recordings:
            print(
                f"dualres-viz: serving {len(self.recordings)} recording(s) at {self.url}; "
                "the web viewer is at http://localhost:9090 — Ctrl-C to stop",
                file=sys.stderr,
            )
            try:
                while True:
                    time.sleep(1)
            except KeyboardInterrupt:
                pass

    def abort(self) -> None:
        for part in self.parts:
            part.unlink(missing_ok=True)

    def _finish_save(self, path: Path) -> None:
        if not self.parts:
            return
        partial = path.with_name(path.name + PARTIAL_SUFFIX)
        if len(self.parts) == 1:
            os.replace(self.parts[0], partial)
        else:
            cmd = [_rerun_cli(), "rrd", "merge", *map(str, self.parts), "-o", str(partial)]
            env = {**os.environ, "RUST_LOG": "warn"}
            done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
            self.abort()
            if done.returncode != 0:
                partial.unlink(missing_ok=True)
                last = (done.stderr.strip().splitlines() or ["no output"])[-1]
                raise DualresError(f"{path}: merging the recordings failed ({last})")
        os.replace(partial, path)
