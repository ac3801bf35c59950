"""Synthetic samples for the trainer tests: real tensors with sample_schema keys, tiny images."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from dualres.data.contract import SIM_STATE_DIM
from dualres.data.shards import columns as S
from dualres.train.config import TrainConfig
from dualres.train.data import InMemorySource


def synthetic_split(
    n: int,
    seed: int,
    fovea_hw: tuple[int, int] = (24, 28),
    periphery_hw: tuple[int, int] = (18, 32),
) -> dict[str, torch.Tensor]:
    """``n`` rows whose images carry the labels (a bright square where the gaze is)."""
    g = np.random.default_rng(seed)
    is_fast = g.random(n) < 0.5
    is_failure = g.random(n) < 0.15
    is_recovery = ~is_failure & (g.random(n) < 0.25)
    gaze = g.uniform(-0.8, 0.8, (n, 4)).astype(np.float32)
    periphery = g.integers(0, 40, (n, 6, *periphery_hw), dtype=np.uint8)
    fovea = g.integers(0, 40, (n, 6, *fovea_hw), dtype=np.uint8)
    fovea[is_fast, :3] += 120
    fovea[is_failure, 3:] += 120
    for i in range(n):
        x = int((gaze[i, 0] + 1) / 2 * (periphery_hw[1] - 4))
        y = int((gaze[i, 1] + 1) / 2 * (periphery_hw[0] - 4))
        periphery[i, :, y : y + 4, x : x + 4] = 255
    action = g.normal(0, 0.003, (n, 6)).astype(np.float32)
    action[:, 0] += np.where(is_fast, 0.01, 0.0)
    sim_state = g.normal(0, 0.05, (n, SIM_STATE_DIM)).astype(np.float32)  # drawn last: the
    # other columns are what they were before the state column existed
    return {
        S.SIM_STATE: torch.from_numpy(sim_state),
        S.PERIPHERY: torch.from_numpy(periphery),
        S.FOVEA: torch.from_numpy(fovea),
        S.ACTION: torch.from_numpy(action),
        S.GRIPPER: torch.from_numpy((g.random(n) < 0.5).astype(np.float32)),
        S.GAZE: torch.from_numpy(gaze),
        S.PROPRIO: torch.from_numpy(g.normal(0, 1, (n, 7)).astype(np.float32)),
        S.IS_FAST: torch.from_numpy(is_fast),
        S.IS_FAILURE: torch.from_numpy(is_failure),
        S.IS_RECOVERY: torch.from_numpy(is_recovery),
        S.RECOVERY_STEPS_LEFT: torch.from_numpy(
            np.where(is_failure, g.integers(3, 12, n), 0).astype(np.int32)
        ),
        S.EPISODE_INDEX: torch.from_numpy((np.arange(n) // 8).astype(np.int32)),
        S.STEP: torch.from_numpy((np.arange(n) % 8).astype(np.int32)),
    }


def synthetic_source(n_train: int = 48, n_val: int = 16, **manifest: Any) -> InMemorySource:
    return InMemorySource(
        {"train": synthetic_split(n_train, 0), "val": synthetic_split(n_val, 1)},
        {"variant": "dual", **manifest},
    )


def tiny_config(**overrides: Any) -> TrainConfig:
    values: dict[str, Any] = {
        "epochs": 2,
        "batch_size": 8,
        "max_train_batches": 2,
        "max_val_batches": 2,
        "metrics_max_samples": 16,
        "periphery_channels": (4, 4),
        "fovea_channels": (4, 4),
        "fc_units": 16,
        "mdn_components": 2,
        "fovea_first_stride": 1,  # the tiny 24x28 test crops keep their resolution
    }
    values.update(overrides)
    return TrainConfig(**values)


@pytest.fixture
def source() -> InMemorySource:
    return synthetic_source()
