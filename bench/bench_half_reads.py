"""What a training sample of the half-resolution ablation costs to read, against the dual
variant's, measured in the same process.

    python bench/bench_half_reads.py [--logs 2] [--steps 60] [--repeat 3]

Writes synthetic 1280x720 stereo logs (bench_export's q90 frames) into a temporary directory,
exports them as ``dual``, as ``half`` (the logs' JPEG bytes, decoded and resized with INTER_AREA
on read) and as ``half --reduced-decode`` (decoded straight at 640x360 by libjpeg's DCT scaling),
then, pinned to one core with OpenCV and torch on one thread, reads every sample's periphery and
fovea the way dualres-train does (``train.data.ShardSource(...).dataset``: for ``half``, the
periphery and the 71x60 fovea made from the decoded frames). The baseline is bench_export's
floor in the same process: a bare loop that only decodes both JPEG frames of every step (the
``dual`` read, views of the mapped pixels, is printed too). Prints the best of ``--repeat``
passes in ms per sample by wall clock and by CPU time, and the ratio to the floor; each half row
also as made from the stacked (6, 360, 640) ``half`` column (``HalfResolutionDataset`` over it),
which copies every frame twice more.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import torch
from torch.utils.data import Dataset

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_export import decode_floor, encoded_pairs, write_logs  # noqa: E402

from dualres.data.shards import columns as S  # noqa: E402
from dualres.data.shards.dataset import ShardDataset  # noqa: E402
from dualres.export.export import ExportConfig, run_export  # noqa: E402
from dualres.train.data import HalfResolutionDataset, ShardSource  # noqa: E402

EXPORTS = {
    "dual": ExportConfig(variant="dual", val_fraction=0.0),
    "half": ExportConfig(variant="half", val_fraction=0.0),
    "half --reduced-decode": ExportConfig(variant="half", val_fraction=0.0, reduced_decode=True),
}


def read_pass(shards: Path, repeat: int, stacked: bool = False) -> tuple[float, float, int]:
    """Best (wall s, CPU s) over ``repeat`` passes reading every sample's periphery and fovea,
    and the sample count. ``stacked``: made from the (6, 360, 640) ``half`` column instead of
    the shards' frames (what the trainer reads)."""
    columns = [S.PERIPHERY, S.FOVEA, S.GAZE]
    if stacked:
        base = ShardDataset(shards, "all", columns=[S.HALF, S.GAZE])
        ds: Dataset[dict[str, torch.Tensor]] = HalfResolutionDataset(base, columns)
    else:
        ds = ShardSource(shards).dataset("all", columns)
    n = len(ds)  # type: ignore[arg-type]
    ds[0]  # the shards mapped and indexed before the clock starts
    wall = cpu = float("inf")
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        for i in range(n):
            ds[i]
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu, n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--logs", type=int, default=2)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        logs = write_logs(root / "logs", args.logs, args.steps)
        pairs = encoded_pairs(logs)
        floor = decode_floor(pairs, args.repeat)
        results = {"decode floor (both frames)": (*floor, len(pairs))}
        for name, config in EXPORTS.items():
            out = root / name.replace(" ", "_")
            run_export(logs, out, config, progress=False)
            results[name] = read_pass(out, args.repeat)
            if name != "dual":
                results[f"{name}, from the half column"] = read_pass(out, args.repeat, True)
    wall0, cpu0, steps = results["decode floor (both frames)"]
    print(f"{args.logs} logs x {args.steps} stereo steps of 1280x720 JPEG q90, one core")
    print("periphery + fovea of one sample                 ms wall (x floor)   ms CPU (x floor)")
    for name, (wall, cpu, n) in results.items():
        w, c = wall / n, cpu / n
        print(
            f"{name:<46}: {1e3 * w:7.2f} ({w / (wall0 / steps):5.2f}x)"
            f"   {1e3 * c:7.2f} ({c / (cpu0 / steps):5.2f}x)"
        )


if __name__ == "__main__":
    main()
