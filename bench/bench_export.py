"""Export throughput vs the decode-bound floor, measured in the same process.

    python bench/bench_export.py [--logs 2] [--steps 60] [--jobs 2] [--variants dual,periphery]

Writes synthetic 1280x720 stereo logs (q90 JPEG of a textured scene, about the size of a real
ZED frame) with sidecars into a temporary directory, then measures on one core (the process is
pinned with sched_setaffinity, OpenCV on one thread):

- floor: a bare loop that only JPEG-decodes both frames of every step (bytes already in memory),
- export: ``run_export(jobs=1)`` per variant (reading the log, hashing it, decoding, periphery,
  fovea, Arrow writing, manifest),
- decode + periphery + crop: the same loop plus the dual variant's image work and no I/O (the
  most an exact dual export can reach: INTER_AREA alone costs about a quarter of a decode),
- with ``--jobs N``: ``run_export(jobs=N)`` unpinned, against ``--jobs 1`` unpinned (wall clock),

and prints stereo steps/s and the ratio to the floor by wall clock and by CPU time (this
process plus its children: robust on a shared machine), and bytes per sample of each variant.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "annotate"))

from exportsynth import make_annotation  # noqa: E402

from dualres.data.contract import CameraCalibration, EpisodeMetadata  # noqa: E402
from dualres.data.io.episode import load_episode  # noqa: E402
from dualres.data.io.writer import LogWriter, encode_jpeg  # noqa: E402
from dualres.data.labels.sidecar import sidecar_path, write_sidecar  # noqa: E402
from dualres.data.vision.image import foveate, periphery  # noqa: E402
from dualres.export.export import ExportConfig, run_export  # noqa: E402

WIDTH, HEIGHT = 1280, 720
STEP_NS = 100_000_000


def scene(seed: int) -> np.ndarray:
    """A textured RGB scene; q90 JPEG of it is ~100-150 kB, like a ZED Mini frame."""
    rng = np.random.default_rng(seed)
    img = cv2.resize(
        rng.integers(40, 220, (9, 16, 3), dtype=np.uint8),
        (WIDTH, HEIGHT),
        interpolation=cv2.INTER_CUBIC,
    )
    for _ in range(30):
        color = tuple(int(c) for c in rng.integers(0, 255, 3))
        center = (int(rng.integers(0, WIDTH)), int(rng.integers(0, HEIGHT)))
        cv2.circle(img, center, int(rng.integers(5, 80)), color, -1)
    noisy = img.astype(np.float32) + rng.normal(0, 1.5, img.shape)
    return cv2.GaussianBlur(np.clip(noisy, 0, 255).astype(np.uint8), (0, 0), 0.8)


def write_logs(directory: Path, count: int, steps: int) -> list[Path]:
    calib = [
        CameraCalibration(WIDTH, HEIGHT, 700.0, 700.0, WIDTH / 2, HEIGHT / 2, b, f)
        for b, f in ((0.0, "camera_left"), (0.063, "camera_right"))
    ]
    frames = [encode_jpeg(scene(s)) for s in range(8)]
    logs = []
    for k in range(count):
        path = directory / f"bench{k:02d}.mcap"
        with LogWriter(path, EpisodeMetadata(seed=k), calib[0], calib[1]) as log:
            for i in range(steps):
                t = i * STEP_NS
                log.write_frame("left", t, frames[(i + k) % len(frames)])
                log.write_frame("right", t + 1000, frames[(i + k + 3) % len(frames)])
                log.write_ee_pose(t, (0.002 * i, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
                log.write_gripper(t, 0.0)
                gx, gy = 100 + (i * 37) % 1080, 60 + (i * 23) % 600
                log.write_gaze(t, (gx, gy), True, (gx - 20, gy), True)
        write_sidecar(make_annotation(path, (5, 6), (7, 9)), sidecar_path(path))
        logs.append(path)
    return logs


def encoded_pairs(logs: list[Path]) -> list[tuple[bytes, bytes]]:
    pairs = []
    for log in logs:
        ep = load_episode(log)
        with ep.frames() as frames:
            pairs += [(a.data, b.data) for _, a, b in frames.iter_encoded()]
    return pairs


def decode_floor(pairs: list[tuple[bytes, bytes]], repeat: int = 2) -> tuple[float, float]:
    """Best (wall s, CPU s) of a bare loop that JPEG-decodes both frames of every step."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        with Clock() as clock:
            for left, right in pairs:
                cv2.imdecode(np.frombuffer(left, np.uint8), cv2.IMREAD_COLOR)
                cv2.imdecode(np.frombuffer(right, np.uint8), cv2.IMREAD_COLOR)
        wall, cpu = min(wall, clock.wall), min(cpu, clock.cpu)
    return wall, cpu


class Clock:
    """Wall and CPU seconds (this process plus finished child processes) of a block."""

    def __enter__(self) -> Clock:
        self.wall0, self.cpu0 = time.perf_counter(), _cpu()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.wall0
        self.cpu = _cpu() - self.cpu0


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _decode_all(pairs: list[tuple[bytes, bytes]]) -> None:
    cv2.setNumThreads(1)
    for left, right in pairs:
        cv2.imdecode(np.frombuffer(left, np.uint8), cv2.IMREAD_COLOR)
        cv2.imdecode(np.frombuffer(right, np.uint8), cv2.IMREAD_COLOR)


def parallel_floor(pairs: list[tuple[bytes, bytes]], procs: int) -> float:
    """Wall seconds of the bare decode loop split over ``procs`` processes (a pool started
    beforehand): how much parallelism the machine gives right now."""
    with get_context("forkserver").Pool(procs) as pool:
        pool.map(_decode_all, [pairs[:1]] * procs)  # start the workers
        started = time.perf_counter()
        pool.map(_decode_all, [pairs[i::procs] for i in range(procs)])
        return time.perf_counter() - started


def vision_loop(pairs: list[tuple[bytes, bytes]], repeat: int = 2) -> tuple[float, float]:
    """Best (wall s, CPU s) of decode + periphery (INTER_AREA) + fovea crop, no I/O at all."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        with Clock() as clock:
            for left, right in pairs:
                for data in (left, right):
                    frame = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                    periphery(frame)
                    foveate(frame, (640.0, 360.0)).copy()
        wall, cpu = min(wall, clock.wall), min(cpu, clock.cpu)
    return wall, cpu


def export(
    logs: list[Path], out: Path, variant: str, jobs: int, reduced: bool = False, repeat: int = 2
) -> tuple[int, float, float, dict]:
    """(stereo steps, best wall s, best CPU s, manifest) of ``repeat`` whole exports."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        shutil.rmtree(out, ignore_errors=True)
        config = ExportConfig(variant=variant, reduced_decode=reduced)
        with Clock() as clock:
            summary = run_export(logs, out, config, jobs=jobs, progress=False)
        wall, cpu = min(wall, clock.wall), min(cpu, clock.cpu)
    steps = sum(e.steps for e in summary.manifest.episodes)
    return steps, wall, cpu, summary.manifest


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--logs", type=int, default=2)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--variants", default="dual,periphery,half,full,mono")
    args = p.parse_args()
    cv2.setNumThreads(1)
    all_cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(all_cpus)})
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        logs = write_logs(root / "logs", args.logs, args.steps)
        kb = np.mean([len(f) for f in [encode_jpeg(scene(0))]]) / 1e3
        print(
            f"{len(logs)} logs x {args.steps} stereo steps of {WIDTH}x{HEIGHT} JPEG q90 "
            f"(~{kb:.0f} kB per frame), one core"
        )
        pairs = encoded_pairs(logs)
        steps = len(pairs)
        export(logs[:1], root / "warm-up", "dual", jobs=1, repeat=1)  # imports, page cache
        floors = []
        print("                                    stereo steps/s (ratio to the decode floor)")
        print("                                     wall clock        CPU time    kB/sample")
        for variant in filter(None, args.variants.split(",")):
            for reduced in (False, True) if variant == "periphery" else (False,):
                floor_wall, floor_cpu = decode_floor(pairs)  # beside each export: shared machine
                floors.append((floor_wall, floor_cpu))
                n, wall, cpu, manifest = export(
                    logs, root / f"out-{variant}", variant, jobs=1, reduced=reduced
                )
                rows = manifest.rows.total
                kb = sum(s.bytes for s in manifest.shards) / rows / 1e3
                name = variant + (" --reduced-decode" if reduced else "")
                print(
                    f"export {name:27s}: {n / wall:6.1f} ({floor_wall / wall:4.2f}x)  "
                    f"{n / cpu:6.1f} ({floor_cpu / cpu:4.2f}x)  {kb:8.1f}"
                )
        if not floors:
            floors.append(decode_floor(pairs))
        best_wall = min(w for w, _ in floors)
        best_cpu = min(c for _, c in floors)
        print(
            f"decode floor (best)               : {steps / best_wall:6.1f}          "
            f"{steps / best_cpu:6.1f}         ({1e3 * best_cpu / steps:.2f} ms CPU per step)"
        )
        vision_wall, vision_cpu = vision_loop(pairs)
        print(
            f"decode + periphery + crop only    : {steps / vision_wall:6.1f} "
            f"({best_wall / vision_wall:4.2f}x)  {steps / vision_cpu:6.1f} "
            f"({best_cpu / vision_cpu:4.2f}x)   the most an exact dual export can reach"
        )
        if args.jobs > 1:  # wall clock only: pool workers are not our children (forkserver)
            os.sched_setaffinity(0, all_cpus)
            walls: dict[int, float] = {1: float("inf"), args.jobs: float("inf")}
            floors_n: dict[int, float] = {1: float("inf"), args.jobs: float("inf")}
            for _ in range(2):  # interleaved, best of two: the machine is shared
                for jobs in walls:
                    floors_n[jobs] = min(floors_n[jobs], parallel_floor(pairs, jobs))
                    n, wall, _, _ = export(logs, root / f"out-jobs{jobs}", "dual", jobs, repeat=1)
                    walls[jobs] = min(walls[jobs], wall)
            j = args.jobs
            print(
                f"unpinned, wall clock: export dual --jobs 1 {n / walls[1]:6.1f}, --jobs {j} "
                f"{n / walls[j]:6.1f} stereo steps/s = {walls[1] / walls[j]:.2f}x; the bare "
                f"decode loop in 1 vs {j} processes: {floors_n[1] / floors_n[j]:.2f}x; "
                f"export --jobs {j} vs decode in {j} processes: {floors_n[j] / walls[j]:.2f}x "
                f"(pool start-up included; {os.cpu_count()} cores, load average "
                f"{os.getloadavg()[0]:.1f})"
            )


if __name__ == "__main__":
    main()
