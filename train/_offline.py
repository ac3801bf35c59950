"""The trainer's offline metrics of one trained network on its validation rows: per-phase L1 of
the action networks, the close-onset decision of the gripper network (dualres.train.offline_metrics),
and the gripper's decision threshold. Also the grasp-window targets the gripper trains on."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dualres.data.shards import columns as S
from dualres.data.shards.dataset import normalise_action

from . import offline_metrics as om
from ._batches import outputs
from ._setup import Context
from .config import GRIPPER, NetSpec, TrainConfig
from .networks import DualResNet
from .phases import grasp_window, phase_labels


def gripper_targets(config: TrainConfig, labels: dict[str, np.ndarray]) -> np.ndarray | None:
    """The gripper network's targets for every row of a split under ``config.gripper_labels``:
    None for the operator's command (the stored column), else the command with the grasp window's
    open rows set to 1."""
    if config.gripper_labels == "command":
        return None
    command = labels[S.GRIPPER].astype(np.float32)
    window = grasp_window(
        labels[S.EPISODE_INDEX],
        labels[S.STEP],
        command,
        labels[S.PROPRIO],
        radius_m=config.grasp_window_m,
    )
    return np.where(window, np.float32(1.0), command)


def split_phases(labels: dict[str, np.ndarray]) -> np.ndarray:
    """Every row's phase (dualres.train.phases) from a split's label columns."""
    return phase_labels(
        labels[S.EPISODE_INDEX],
        labels[S.STEP],
        gripper=labels[S.GRIPPER],
        is_fast=labels[S.IS_FAST],
        is_failure=labels[S.IS_FAILURE],
        is_recovery=labels[S.IS_RECOVERY],
        position_m=labels[S.PROPRIO],
    )


def offline_metrics(
    net: DualResNet,
    spec: NetSpec,
    val_ds: Any,
    val_idx: np.ndarray,
    val_labels: dict[str, np.ndarray],
    ctx: Context,
) -> dict[str, Any]:
    """``{"per_phase_l1": ...}`` for an action network, ``{"onsets": ..., "decision_threshold":
    ...}`` for the gripper network, ``{}`` for the others or without validation rows."""
    if len(val_idx) == 0 or not (spec.target == "action" or spec.name == GRIPPER):
        return {}
    out, target = outputs(net, val_ds, val_idx, ctx)
    if spec.target == "action":
        norm = normalise_action(target.to(ctx.action_mean.device), ctx.action_mean, ctx.action_std)
        err = (out - norm.cpu()).abs().numpy()
        return {"per_phase_l1": om.per_phase_l1(err, split_phases(val_labels)[val_idx])}
    prob = torch.sigmoid(out.reshape(-1)).numpy()
    rows = (val_labels[S.EPISODE_INDEX][val_idx], val_labels[S.STEP][val_idx])
    command = val_labels[S.GRIPPER][val_idx]  # the operator's onsets, whatever the targets
    threshold = ctx.config.gripper_threshold
    if threshold is None:
        threshold = om.choose_threshold(prob, *rows, command)
    return {
        "decision_threshold": float(threshold),
        "onsets": om.onset_report(prob, *rows, command, threshold),
        "onsets_at_0.5": om.onset_report(prob, *rows, command, 0.5),
    }
