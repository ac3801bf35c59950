"""Multiply-accumulates per control step, counted by torch's FLOP counter (MACs = FLOPs / 2).

Networks are built on the meta device, so counting the 1280x720 no-gaze configuration allocates
no weights. A control step of Algorithm 1 is counted as every network of the pipeline run once on
one sample (the step predictor and two of the three action networks do not run at every step, so
this is an upper bound; the per-network counts are reported too).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch
from torch.utils.flop_counter import FlopCounterMode

from dualres.data.contract import SIM_STATE_DIM
from dualres.data.shards.columns import SIM_STATE

from .choices import Ablation
from .config import FULL, TrainConfig, network_specs
from .networks import (
    HEAD_COLUMN_DIMS,
    DualResNet,
    image_shapes_for,
    model_args,
)
from .records import MacsReport

if TYPE_CHECKING:
    from .data import SampleSource

FULL_HW = image_shapes_for()[FULL]


def network_macs(
    net: DualResNet,
    in_channels: int,
    image_shapes: dict[str, tuple[int, int]],
    device: str | torch.device = "meta",
) -> int:
    """MACs of one forward pass on one sample."""
    batch = {
        src: torch.empty((1, in_channels, *image_shapes[src]), dtype=torch.uint8, device=device)
        for src in net.trunks
        if src != SIM_STATE
    }
    if SIM_STATE in net.trunks:
        batch[SIM_STATE] = torch.empty((1, SIM_STATE_DIM), device=device)
    for column in net.head_columns:
        batch[column] = torch.empty((1, HEAD_COLUMN_DIMS[column]), device=device)
    with FlopCounterMode(display=False) as counter:
        net.eval()(batch)
    return int(counter.get_total_flops()) // 2


def pipeline_macs(
    config: TrainConfig, in_channels: int, image_shapes: dict[str, tuple[int, int]]
) -> dict[str, int]:
    """MACs per network of a config's pipeline, plus their sum under "total"."""
    out: dict[str, int] = {}
    for name, spec in network_specs(config).items():
        with torch.device("meta"):
            from .networks import build_network

            net = build_network(model_args(spec, in_channels, image_shapes, config))
        out[name] = network_macs(net, in_channels, image_shapes)
    out["total"] = sum(out.values())
    return out


def macs_versus_full(
    config: TrainConfig, in_channels: int, image_shapes: dict[str, tuple[int, int]]
) -> MacsReport:
    """This pipeline's MACs next to the same networks on 1280x720 frames without gaze."""
    # inputs of networks this run did not train get the paper's sizes
    image_shapes = {**image_shapes_for(), **image_shapes}
    mine = pipeline_macs(dataclasses.replace(config, networks=()), in_channels, image_shapes)
    full_cfg = dataclasses.replace(
        config, ablation=Ablation.NO_GAZE_1280X720, networks=(), gaze_refinement_steps=0
    )
    full = pipeline_macs(full_cfg, in_channels, {**image_shapes, FULL: FULL_HW})
    return {
        "pipeline_gmacs": mine["total"] / 1e9,
        "no_gaze_1280x720_gmacs": full["total"] / 1e9,
        "ratio": full["total"] / max(mine["total"], 1),
        "per_network_gmacs": {k: v / 1e9 for k, v in mine.items() if k != "total"},
    }


def larger_inputs_gmacs(source: SampleSource, config: TrainConfig) -> dict[str, float] | None:
    """G MACs of one forward pass of each network, at the shards' image sizes, where an input is
    larger than the committed run's (Table I (b) at 1280x720): what the training plan slows its
    rates by (train/progress.py). None otherwise, or where the inputs cannot be read here (the
    trainer says why)."""
    from dualres.data.errors import ContractError
    from dualres.data.shards import columns as S

    from .data import input_shapes

    try:
        channels, hw = input_shapes(source, config)
    except (ContractError, KeyError, OSError):
        return None
    committed = image_shapes_for()
    largest = max(math.prod(committed[c]) for c in (S.FOVEA, S.PERIPHERY))
    if all(h * w <= largest for h, w in hw.values()):
        return None  # the rates SAMPLES_PER_S were measured at these sizes or larger
    macs = pipeline_macs(config, channels, hw)
    return {name: macs[name] / 1e9 for name in network_specs(config)}
