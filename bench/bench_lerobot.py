"""The LeRobot bridge's speed vs the video floor, measured in the same process.

    python bench/bench_lerobot.py [--logs 2] [--steps 60]

Writes synthetic 1280x720 stereo logs with sidecars (bench_export's textured scenes, q90 JPEG)
into a temporary directory, pins the process to one core (OpenCV on one thread) and measures:

- export floor: a bare loop that JPEG-decodes both frames of every step (bytes in memory) and
  encodes them into two MP4 files with the export's own encoder settings (the work no LeRobot
  export of JPEG logs can avoid),
- export: ``run_lerobot_export`` (reading and hashing the logs, labels, videos, parquet, stats),
- import floor: a bare loop that decodes both exported videos and JPEG-encodes every frame at
  the import's quality,
- import: ``run_lerobot_import`` of the exported dataset (the logs it writes included),

and prints stereo steps/s and the ratio floor time / tool time, by wall clock and by CPU time
(this process and its children). The issue's target: each ratio >= 0.5.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_export import Clock, encoded_pairs, write_logs  # noqa: E402

from dualres.data.io.writer import encode_jpeg  # noqa: E402
from dualres.lerobot import layout as L  # noqa: E402
from dualres.lerobot.export import run_lerobot_export  # noqa: E402
from dualres.lerobot.importer import run_lerobot_import  # noqa: E402
from dualres.lerobot.video import VideoConfig, VideoWriter, decode_frames  # noqa: E402

WIDTH, HEIGHT = 1280, 720


def export_floor(pairs: list[tuple[bytes, bytes]], out: Path) -> tuple[float, float]:
    with Clock() as clock:
        writers = [
            VideoWriter(out / f"floor_{side}.mp4", 10, WIDTH, HEIGHT, VideoConfig())
            for side in "lr"
        ]
        for left, right in pairs:
            for writer, data in zip(writers, (left, right), strict=True):
                rgb = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR_RGB)
                writer.add(rgb)
        for writer in writers:
            writer.close()
    return clock.wall, clock.cpu


def import_floor(dataset: Path, quality: int = 95) -> tuple[float, float]:
    with Clock() as clock:
        for key in (L.LEFT_IMAGE, L.RIGHT_IMAGE):
            for path in sorted((dataset / "videos" / key).rglob("*.mp4")):
                for _, rgb in decode_frames(path):
                    encode_jpeg(rgb, quality)
    return clock.wall, clock.cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--logs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=60)
    args = parser.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        logs = write_logs(root, args.logs, args.steps)
        pairs = encoded_pairs(logs)
        steps = len(pairs)
        rows = []
        floor = export_floor(pairs, root)
        with Clock() as clock:
            run_lerobot_export(logs, root / "ds", progress=False)
        rows.append(("export", floor, (clock.wall, clock.cpu)))
        floor = import_floor(root / "ds")
        with Clock() as clock:
            run_lerobot_import(root / "ds", root / "back", progress=False)
        rows.append(("import", floor, (clock.wall, clock.cpu)))
        kb = sum(p.stat().st_size for p in (root / "ds").rglob("*.mp4")) / 1024 / (2 * steps)
    print(
        f"{args.logs} logs x {args.steps} steps = {steps} stereo steps at 1280x720, one core; "
        f"video {kb:.1f} kB per frame"
    )
    print("| | floor steps/s (wall / CPU) | tool steps/s (wall / CPU) | ratio wall | ratio CPU |")
    print("|---|---|---|---|---|")
    for name, (fw, fc), (tw, tc) in rows:
        print(
            f"| {name} | {steps / fw:.1f} / {steps / fc:.1f} | {steps / tw:.1f} / {steps / tc:.1f} "
            f"| {fw / tw:.2f}x | {fc / tc:.2f}x |"
        )


if __name__ == "__main__":
    started = time.perf_counter()
    main()
    print(f"({time.perf_counter() - started:.0f} s)")
