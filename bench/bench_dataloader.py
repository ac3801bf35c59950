"""Dataloader throughput on one core vs what a training step consumes, and its peak memory.

    python bench/bench_dataloader.py [--samples 1200] [--batch 64]

Exports synthetic logs (320x180 frames: the samples have the real 6x72x128 periphery and
6x120x142 fovea) twice, with small and with large shards, then, pinned to one core with one torch
thread:

- loader: ``DataLoader(ShardDataset(..., columns=net columns), batch_size=64, shuffle=True,
  num_workers=0)`` samples/s for the fovea net's and the periphery net's
  columns;
- trainer: forward + backward + Adam step of a small conv net on a 6x120x142 batch of 64, in the
  same process (DESIGN.md: ~65 samples/s with 2 threads), as samples/s;
- memory: the growth of the process's anonymous memory (RssAnon) over an epoch, for both shard
  sizes (image bytes stay in the page cache: file-backed pages, RssFile);
- bytes per sample on disk of the dual variant.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "annotate"))

from exportsynth import write_logs  # noqa: E402

from dualres.data.shards import columns as S  # noqa: E402
from dualres.data.shards.dataset import ShardDataset  # noqa: E402
from dualres.export.export import ExportConfig, run_export  # noqa: E402

FOVEA_NET = [S.FOVEA, S.ACTION, S.IS_FAST, S.IS_FAILURE, S.PROPRIO]
PERIPHERY_NET = [S.PERIPHERY, S.ACTION, S.GAZE, S.IS_FAST]


def rss_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def loader_rate(shard_dir: Path, columns: list[str], batch: int) -> tuple[float, int, int]:
    """(samples/s over one epoch, RssAnon growth kB, RssFile growth kB)."""
    ds = ShardDataset(shard_dir, "all", columns=columns)
    loader = DataLoader(
        ds,
        batch_size=batch,
        shuffle=True,
        num_workers=0,
        generator=torch.Generator().manual_seed(0),
    )
    anon0, file0 = rss_kb("RssAnon"), rss_kb("RssFile")
    peak = anon0
    n = 0
    started = time.perf_counter()
    for b in loader:
        n += int(b[columns[0]].shape[0])
        peak = max(peak, rss_kb("RssAnon"))
    seconds = time.perf_counter() - started
    grew_file = rss_kb("RssFile") - file0
    ds.close()
    return n / seconds, peak - anon0, grew_file


class SmallConvNet(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = 6
        for out in (32, 32, 64, 64):
            layers += [nn.Conv2d(c, out, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2)]
            c = out
        self.trunk = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.head = nn.Sequential(nn.Linear(c, 200), nn.ReLU(), nn.Linear(200, 6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x.float() / 255.0))


def trainer_rate(batch: int, steps: int = 4) -> float:
    net = SmallConvNet()
    opt = torch.optim.Adam(net.parameters(), 1e-4)
    x = torch.randint(0, 255, (batch, 6, 120, 142), dtype=torch.uint8)
    y = torch.zeros(batch, 6)
    for i in range(steps + 1):
        if i == 1:
            started = time.perf_counter()
        loss = nn.functional.mse_loss(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps * batch / (time.perf_counter() - started)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--samples", type=int, default=1200, help="samples per export")
    p.add_argument("--batch", type=int, default=64)
    args = p.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        steps = 101
        logs = write_logs(root / "logs", max(1, args.samples // (steps - 1)), steps=steps)
        exports = {}
        for label, mb in (("4 MiB shards", 4), ("256 MiB shards", 256)):
            out = root / f"shards-{mb}"
            summary = run_export(
                logs, out, ExportConfig(max_shard_bytes=mb << 20, val_fraction=0.0), progress=False
            )
            exports[label] = (out, summary.manifest)
        manifest = exports["4 MiB shards"][1]
        rows = manifest.rows.total
        disk = sum(s.bytes for s in manifest.shards)
        print(
            f"{rows} dual samples, {disk / rows / 1e3:.1f} kB per sample on disk; one core, "
            f"batch {args.batch}"
        )
        trainer = trainer_rate(args.batch)
        print(f"trainer (small conv net, 6x120x142, fwd+bwd+Adam): {trainer:8.1f} samples/s")
        for label, (out, m) in exports.items():
            n_shards = len(m["shards"])
            for net, columns in (("fovea net", FOVEA_NET), ("periphery net", PERIPHERY_NET)):
                rate, anon_kb, file_kb = loader_rate(out, columns, args.batch)
                print(
                    f"loader {net:13s} {label:15s} ({n_shards:3d} files): {rate:8.1f} "
                    f"samples/s = {rate / trainer:6.1f}x the trainer; RssAnon +{anon_kb / 1e3:.1f}"
                    f" MB, RssFile +{file_kb / 1e3:.1f} MB over the epoch"
                )


if __name__ == "__main__":
    main()
