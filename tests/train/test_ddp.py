"""Data-parallel training with two CPU processes (gloo), as torchrun would run it."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from train_fixtures import synthetic_source, tiny_config

from dualres.train import trainer

NETWORKS = ("gaze", "speed_classifier")


def _worker(rank: int, world: int, port: int, run_dir: str) -> None:
    os.environ.update(
        {
            "RANK": str(rank),
            "WORLD_SIZE": str(world),
            "LOCAL_RANK": str(rank),
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
        }
    )
    torch.set_num_threads(1)
    config = tiny_config(epochs=2, networks=NETWORKS, max_train_batches=None)
    try:
        metrics = trainer.train(
            synthetic_source(64, 16), config, Path(run_dir), device="cpu", log=lambda s: None
        )
        Path(run_dir, f"rank{rank}.json").write_text(
            json.dumps(
                {
                    "world": metrics["processes"],
                    "samples": [h["samples"] for h in metrics["networks"]["gaze"]["history"]],
                }
            )
        )
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_two_process_ddp_trains_and_rank0_writes(tmp_path: Path) -> None:
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert ranks[0]["world"] == ranks[1]["world"] == 2
    # 64 training rows, batch 8, 2 processes: each takes 32 rows = 4 batches, 64 samples in all
    assert ranks[0]["samples"] == [64, 64]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["processes"] == 2
    assert set(metrics["networks"]) == set(NETWORKS)
    for name in NETWORKS:
        assert torch.load(tmp_path / "checkpoints" / f"{name}.pt", weights_only=True)["epoch"] >= 1
