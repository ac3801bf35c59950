"""Benchmark dualres-viz: writing the .rrd of a 300-step stereo episode (1280x720 JPEG).

Ratios, both measured in this process on the same log:
  * time to write the .rrd  vs  time to read every message of the log with the bare reader
    (LogReader.iter_decoded over all topics)                                  target <= 2x
  * size of the .rrd        vs  the JPEG bytes of the log's frames            target <= 1.1x

    python bench/bench_viz.py [--steps 300] [--network-stride 1,10,0] [--keep DIR]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from dualres.data.contract import CameraCalibration, EpisodeMetadata
from dualres.data.io.reader import LogReader
from dualres.data.io.writer import LogWriter, encode_jpeg
from dualres.viz.cli import main as viz_main

W, H = 1280, 720
STEP_NS = 100_000_000


def _scene(rng: np.random.Generator) -> np.ndarray:
    """A textured table-top-like background (JPEG q90 of a frame is ~100 kB, like the rig's)."""
    noise = rng.random((H // 32, W // 32, 3)).astype(np.float32)
    texture = cv2.resize(noise, (W, H), interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    base = np.stack([0.45 + 0.2 * xx / W, 0.4 + 0.15 * yy / H, 0.35 + 0.1 * xx / W], -1)
    return np.clip((0.5 * base + 0.5 * texture) * 255, 0, 255).astype(np.uint8)


def write_bench_log(path: Path, steps: int) -> int:
    """A stereo episode; returns the total JPEG bytes of its frames."""
    rng = np.random.default_rng(0)
    scene = _scene(rng)
    calib = CameraCalibration(W, H, 700.0, 700.0, W / 2, H / 2, 0.0, "camera_left")
    right = CameraCalibration(W, H, 700.0, 700.0, W / 2, H / 2, 0.063, "camera_right")
    image_bytes = 0
    log = LogWriter(path, EpisodeMetadata(seed=0), calib, right)
    with log:
        for step in range(steps):
            t = step * STEP_NS
            gx, gy = 400 + 2 * step, 360 + 40 * np.sin(step / 20)
            for eye, shift in (("left", 0), ("right", 24)):
                frame = np.roll(scene, step * 3 + shift, axis=1).copy()
                cv2.circle(frame, (int(gx) - shift, int(gy)), 30, (200, 40, 40), -1)
                jpeg = encode_jpeg(frame, 90)
                image_bytes += len(jpeg)
                log.write_frame(eye, t + (0 if eye == "left" else 1_000_000), jpeg)
            log.write_gaze(t, (gx, gy), True, (gx - 24, gy), True)
            log.write_ee_pose(t, (0.3 + 0.002 * step, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0))
            log.write_gripper(t, float(step > steps // 2), 0.04)
            log.write_joints(t, [f"j{i}" for i in range(6)], [0.01 * step] * 6)
        log.write_event(0, "episode_start")
    return image_bytes


def read_all(path: Path) -> int:
    with LogReader(path) as reader:
        return sum(1 for _ in reader.iter_decoded(list(reader.summary.topics)))


def _best_of(n: int, fn: object) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--network-stride", default="0,10,1", help="comma-separated strides")
    parser.add_argument("--repeat", type=int, default=2, help="best of N runs")
    parser.add_argument("--keep", type=Path, default=None, help="keep the log and .rrd files here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench_viz_"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "bench_episode.mcap"
    t0 = time.perf_counter()
    image_bytes = write_bench_log(log, args.steps)
    print(
        f"log: {args.steps} stereo steps {W}x{H}, {image_bytes / 1e6:.1f} MB of JPEG "
        f"({image_bytes / (2 * args.steps) / 1e3:.0f} kB/frame), "
        f"{log.stat().st_size / 1e6:.1f} MB file, written in {time.perf_counter() - t0:.1f} s"
    )
    t_read = _best_of(args.repeat, lambda: read_all(log))
    print(f"bare reader, all {read_all(log)} messages: {t_read:.3f} s")
    # context, not a target: copying the log file (read + write of the same bytes)
    t_copy = _best_of(args.repeat, lambda: shutil.copyfile(log, work / "copy.mcap"))
    (work / "copy.mcap").unlink()
    print(
        f"file copy of the log (reference): {t_copy:.3f} s = {t_copy / t_read:.2f}x the bare read"
    )
    for stride in (int(s) for s in args.network_stride.split(",")):
        rrd = work / f"bench_stride{stride}.rrd"
        argv = [str(log), "--save", str(rrd), "--network-stride", str(stride)]
        t_viz = _best_of(args.repeat, lambda argv=argv: viz_main(argv))
        size = rrd.stat().st_size
        print(
            f"viz --network-stride {stride}: {t_viz:.3f} s  time ratio {t_viz / t_read:.2f}x "
            f"(target <= 2x)  | .rrd {size / 1e6:.1f} MB  size ratio "
            f"{size / image_bytes:.3f}x (target <= 1.1x)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
