"""Regenerate the README picture: the dualres-viz view of a sample log, in headless Chromium.

    python docs/make_screenshot.py                       # sample_logs/episode_000003.mcap
    python docs/make_screenshot.py LOG -o OUT.png --step N

1. annotate every log in LOG's folder (the threshold is pooled over them, as in ``make demo``);
2. record LOG's view with ``dualres-viz --save`` (network inputs at every step);
3. serve the recording with Rerun's web viewer (``rerun --serve-web``, free ports);
4. open it in headless Chromium with software WebGL over the DevTools protocol, move the time
   cursor to the step (default: the log's first miss), wait, and capture the page;
5. print what a caption needs: steps, threshold, the step shown and the events there.

Needs ``chromium`` (Debian: ``apt-get install -y chromium``) and ``websockets`` (in the venv).
Chromium's own ``--screenshot`` flag fires before the viewer's wasm has loaded, hence the DevTools
protocol and a real-time wait (see docs/viz.md, "How the screenshots were taken").
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DEFAULT_LOG = REPO / "sample_logs" / "episode_000003.mcap"
DEFAULT_OUT = REPO / "docs" / "img" / "viz_screenshot.png"
WINDOW = (1600, 1000)  # px
# Rerun 0.41's web viewer at WINDOW: the time bar's row, the x of its first and last step (it
# spans the recording's whole step range; a click there moves the time cursor) and the row of
# the cursor's triangle above it, dark on a light background
TIME_BAR_Y, TIME_BAR_X0, TIME_BAR_X1, CURSOR_Y = 985, 333.0, 1491.5, 975
PAUSE_BUTTON = (25.0, 985.0)  # the play/pause toggle, bottom left


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="make_screenshot.py",
        description="Screenshot dualres-viz's episode view of a log in headless Chromium.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("log", nargs="?", type=Path, default=DEFAULT_LOG, metavar="LOG")
    p.add_argument("-o", "--out", type=Path, default=DEFAULT_OUT, metavar="FILE", help="PNG")
    p.add_argument(
        "--step",
        type=int,
        default=None,
        metavar="N",
        help="step under the time cursor (default: the first miss, else the middle step)",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=40.0,
        metavar="X",
        help="seconds for the viewer to load and draw (software WebGL on a small CPU is slow)",
    )
    return p


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run(*cmd: str | Path) -> str:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed:\n{done.stderr.strip()}")
    return done.stdout


@contextmanager
def _background(*cmd: str | Path) -> Iterator[subprocess.Popen[bytes]]:
    proc = subprocess.Popen(
        [str(c) for c in cmd], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _facts(log: Path, annotations: Path, step: int | None) -> dict[str, object]:
    """Steps, threshold and the events at the step shown, read as dualres reads them."""
    from dualres.data.io.episode import load_episode

    summary = json.loads((annotations / "summary.json").read_text())
    episode = load_episode(log)
    # the step dualres-viz shows an event at
    steps_of = {f"{e.kind}: {e.detail}": episode.step_of(e.log_time_ns) for e in episode.events}
    misses = [s for text, s in steps_of.items() if text.startswith("miss")]
    if step is None:
        step = misses[0] if misses else len(episode) // 2
    return {
        "log": str(log),
        "steps": len(episode),
        "threshold_mm_per_step": round(summary["threshold_m_per_step"] * 1e3, 3),
        "threshold_rule": summary["threshold_rule"],
        "threshold_pooled_over_logs": summary["totals"]["logs"],
        "step_shown": step,
        "events_by_step": steps_of,
    }


def _time_bar_x(step: float, steps: int) -> float:
    return TIME_BAR_X0 + (TIME_BAR_X1 - TIME_BAR_X0) * step / max(1, steps - 1)


def _cursor_step(png: bytes, steps: int) -> float | None:
    """The step under the time cursor in a screenshot: the triangle's x on the time bar."""
    import cv2

    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    row = image[CURSOR_Y, int(TIME_BAR_X0) - 5 : int(TIME_BAR_X1) + 6]
    dark = np.flatnonzero(row < 100)
    if len(dark) == 0:
        return None
    # the widest run of dark pixels is the triangle (a step's dot is 1-2 px wide)
    runs = np.split(dark, np.flatnonzero(np.diff(dark) > 1) + 1)
    x = max(runs, key=len).mean() + int(TIME_BAR_X0) - 5
    return (x - TIME_BAR_X0) / (TIME_BAR_X1 - TIME_BAR_X0) * max(1, steps - 1)


async def _capture(
    url: str, out: Path, wait_s: float, devtools_port: int, step: int, steps: int
) -> None:
    import websockets

    for _ in range(100):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json") as r:
                targets = json.load(r)
            socket_url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
            break
        except (OSError, StopIteration):
            time.sleep(0.2)
    else:
        raise SystemExit("chromium did not start (is it installed? apt-get install -y chromium)")
    async with websockets.connect(socket_url, max_size=None) as ws:
        ids = iter(range(1, 1_000_000))

        async def call(method: str, **params: object) -> dict[str, object]:
            n = next(ids)
            await ws.send(json.dumps({"id": n, "method": method, "params": params}))
            while (msg := json.loads(await ws.recv())).get("id") != n:
                pass
            return msg

        await call(
            "Emulation.setDeviceMetricsOverride",
            width=WINDOW[0],
            height=WINDOW[1],
            deviceScaleFactor=1,
            mobile=False,
        )
        await call("Page.navigate", url=url)

        async def screenshot() -> bytes:
            shot = await call("Page.captureScreenshot", format="png")
            return base64.b64decode(str(shot["result"]["data"]))  # type: ignore[index]

        async def click(x: float, y: float) -> None:
            for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
                await call(
                    "Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1
                )

        debug = os.environ.get("SCREENSHOT_DEBUG")
        await asyncio.sleep(wait_s)  # real time: the wasm loads, the data streams in, it draws
        # the time cursor to the step: the viewer plays the recording as it loads and keeps
        # "playing" at its end, so pause it (the play/pause button), click the time bar, look
        # where the cursor is, twice (it moves if playback went on), and correct
        target = _time_bar_x(step, steps)
        shown: float | None = None
        await click(*PAUSE_BUTTON)
        for attempt in range(4):
            await click(target, TIME_BAR_Y)
            await call("Input.dispatchMouseEvent", type="mouseMoved", x=5, y=500)
            await asyncio.sleep(4)
            first = _cursor_step(await screenshot(), steps)
            await asyncio.sleep(4)
            png = await screenshot()
            shown = _cursor_step(png, steps)
            if debug:
                Path(f"{debug}_click{attempt}.png").write_bytes(png)
                print(f"click at x={target:.1f}: cursor at {first}, then {shown}", file=sys.stderr)
            if shown is None:
                break
            if first is None or round(first) != round(shown):  # still playing
                await click(*PAUSE_BUTTON)
                continue
            if round(shown) == step:
                break
            target += _time_bar_x(step, steps) - _time_bar_x(round(shown), steps)
        if shown is None or round(shown) != step:
            print(f"warning: the time cursor is at step {shown}, not {step}", file=sys.stderr)
        # headless Chromium repaints on input: move the mouse over an empty spot while the
        # frames and crops at the new time are decoded, so that they are drawn
        for i in range(12):
            await asyncio.sleep(2.5)
            await call("Input.dispatchMouseEvent", type="mouseMoved", x=5 + i % 2, y=500)
            if debug and i % 4 == 3:
                Path(f"{debug}_wait{i}.png").write_bytes(await screenshot())
        png = await screenshot()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial")
    tmp.write_bytes(png)
    os.replace(tmp, out)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("chromium is not installed; on Debian: apt-get install -y chromium")
    log = args.log.resolve()
    with tempfile.TemporaryDirectory(prefix="dualres-screenshot-") as tmp_name:
        tmp = Path(tmp_name)
        annotations = tmp / "annotations"
        logs = sorted(p for p in log.parent.glob("*.mcap") if not p.name.endswith(".annot.mcap"))
        _run(BIN / "dualres-annotate", *logs, "-o", annotations, "-q")
        facts = _facts(log, annotations, args.step)
        rrd = tmp / "view.rrd"
        _run(BIN / "dualres-viz", log, "--annotations", annotations, "--network-stride", "1",
             "--save", rrd, "-q")  # fmt: skip
        grpc, web, devtools = _free_port(), _free_port(), _free_port()
        rerun = [BIN / "rerun", rrd, "--serve-web", "--port", str(grpc)]
        rerun += ["--web-viewer-port", str(web)]
        source = f"rerun+http://127.0.0.1:{grpc}/proxy"
        url = f"http://127.0.0.1:{web}/?url={urllib.parse.quote(source, safe='')}"
        browser = [
            chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", f"--user-data-dir={tmp / 'chromium'}",
            f"--window-size={WINDOW[0]},{WINDOW[1]}", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", f"--remote-debugging-port={devtools}", "about:blank",
        ]  # fmt: skip
        with _background(*rerun), _background(*browser):
            time.sleep(2)  # the viewer's server starts
            step, steps = int(facts["step_shown"]), int(facts["steps"])  # type: ignore[call-overload]
            asyncio.run(_capture(url, args.out, args.wait, devtools, step, steps))
    print(json.dumps(facts, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
