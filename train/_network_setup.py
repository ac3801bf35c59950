"""Per-network set-up of a training run: its seed, its action statistics, the fovea crop jitter,
and reusing an identical network from another run."""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from dualres.data.errors import UsageError
from dualres.data.jsontypes import JsonValue
from dualres.data.shards import columns as S

from ._setup import Context, Log, _plain
from .checkpoint import Checkpoint, load_checkpoint
from .config import GAZE, NetSpec, TrainConfig
from .data import SampleSource, target_column
from .fovea_jitter import FoveaJitter, gaze_residuals_px
from .networks import DualResNet, ModelArgs, model_args, proprio_stats
from .run_config import is_run_dir, load_run_config


def network_seed(seed: int, name: str) -> int:
    """A network's own seed: its initialisation, shuffling and crop jitter do not depend on which
    other networks the run trains, or in what order."""
    return zlib.crc32(f"{seed}:{name}".encode()) & 0x7FFFFFFF


def network_context(ctx: Context, spec: NetSpec, train_actions: np.ndarray) -> Context:
    """The context of one network: an action network normalises its targets with the mean/std
    of its own training rows (``action_normalisation="per_network"``; the fast actions are ~5x
    the slow ones), else with the run's overall statistics."""
    if (
        spec.target != "action"
        or ctx.config.action_normalisation != "per_network"
        or len(train_actions) < 2
    ):
        return ctx
    mean = torch.as_tensor(train_actions.mean(axis=0), dtype=torch.float32)
    std = torch.as_tensor(
        np.maximum(train_actions.std(axis=0), S.ACTION_STD_FLOOR), dtype=torch.float32
    )
    return dataclasses.replace(ctx, action_mean=mean.to(ctx.device), action_std=std.to(ctx.device))


def network_args(
    spec: NetSpec,
    in_channels: int,
    hw: dict[str, tuple[int, int]],
    config: TrainConfig,
    train_labels: dict[str, np.ndarray],
) -> ModelArgs:
    """:func:`model_args` of a network, with the training rows' pose statistics when its head
    sees the pose standardised (``proprio_normalisation``)."""
    args = model_args(spec, in_channels, hw, config)
    if config.proprio_normalisation and args["use_proprio"]:
        args["proprio_stats"] = proprio_stats(train_labels[S.PROPRIO])
    return args


def make_jitter(
    source: SampleSource,
    config: TrainConfig,
    run_dir: Path,
    ctx: Context,
    labels: dict[str, dict[str, np.ndarray]],
    log: Log,
) -> FoveaJitter:
    """The fovea displacement distribution of the run (train/fovea_jitter.py)."""
    seed = network_seed(config.seed, "fovea_jitter")
    mode = config.fovea_jitter
    margin = source.manifest.geometry.fovea_margin_px
    # the half variant cuts its fovea from the whole 640x360 frame on read: any displacement fits
    whole_frame = source.manifest.variant == "half"
    if mode != "none" and margin == 0 and not whole_frame:
        if ctx.rank == 0:
            log(
                f"dualres-train: warning: {source.origin} has no fovea margin, so the fovea "
                "networks train on crops at the recorded gaze only (brittle to gaze error); "
                f"export with --fovea-margin {S.FOVEA_MARGIN_PX} (dualres-export's default)"
            )
        return FoveaJitter("none", seed=seed)
    if mode == "gaze_residuals":
        gaze_ckpt = run_dir / "checkpoints" / f"{GAZE}.pt"
        val_idx = np.arange(len(labels["val"][S.IS_FAST]))
        if not gaze_ckpt.is_file() or len(val_idx) == 0:
            if ctx.rank == 0:
                log(
                    "dualres-train: warning: no trained gaze network or no validation rows for "
                    f"gaze residuals; fovea jitter falls back to gaussian {config.fovea_jitter_px} px"
                )
            return FoveaJitter("gaussian", seed=seed, sd_px=config.fovea_jitter_px)
        from .checkpoint import load_network

        net, ckpt = load_network(gaze_ckpt)
        stereo = ckpt.get("stereo_prior") if config.gaze_decoding == "stereo" else None
        residuals = gaze_residuals_px(
            net.to(ctx.device),
            source.dataset("val", [S.PERIPHERY, S.GAZE, *net.head_columns]),
            val_idx,
            frame_size=source.manifest.frame_size,
            mdn_components=config.mdn_components,
            device=ctx.device,
            stereo_prior=stereo,
        )
        jitter = FoveaJitter(
            mode, seed=seed, residuals_px=residuals, scale=config.fovea_jitter_scale
        )
    else:
        jitter = FoveaJitter(mode, seed=seed, sd_px=config.fovea_jitter_px)
    if ctx.rank == 0:
        within = "the whole frame" if whole_frame else f"margin {margin} px"
        log(f"dualres-train: fovea jitter: {jitter.summary()} ({within})")
    return jitter


def attach_jitter(
    jitter: FoveaJitter, train_ds: Dataset[dict[str, Tensor]], val_ds: Dataset[dict[str, Tensor]]
) -> None:
    """Let the datasets cut displaced crops (shard datasets with a fovea margin, and the
    half-resolution dataset, which cuts from the whole frame)."""
    if jitter.mode == "none":
        return
    for ds, sampler in ((train_ds, jitter.train_sampler), (val_ds, jitter.val_sampler)):
        if hasattr(ds, "fovea_displacement"):
            ds.fovea_displacement = sampler


REUSE_IGNORED = ("ablation", "networks", "threads", "num_workers", "extra")


def _as_json(obj: object) -> JsonValue:
    parsed: JsonValue = json.loads(json.dumps(_plain(obj), sort_keys=True))
    return parsed


def reusable_checkpoint(
    other_run: Path, name: str, args: ModelArgs, config: TrainConfig, source: SampleSource
) -> Checkpoint | None:
    """``other_run``'s checkpoint of network ``name`` if it is the network this run would train:
    the same model arguments (inputs, trunk, rows, sizes), the same training config apart from
    the ablation's name, and the same shards; else None."""
    path = other_run / "checkpoints" / f"{name}.pt"
    if not path.is_file() or not is_run_dir(other_run):
        return None
    trained_on = load_run_config(other_run, need_config=False).shards
    if trained_on is None or Path(trained_on).resolve() != Path(source.origin).resolve():
        return None  # a relative path is relative to the working directory, as recorded
    ckpt = load_checkpoint(path)

    defaults = TrainConfig().to_dict()  # a field the checkpoint predates was at its default

    def training_fields(d: Mapping[str, JsonValue]) -> JsonValue:
        return _as_json({k: v for k, v in {**defaults, **d}.items() if k not in REUSE_IGNORED})

    if _as_json(ckpt.get("model_args")) != _as_json(args):
        return None
    if training_fields(ckpt.get("config", {})) != training_fields(config.to_dict()):
        return None
    return ckpt


@dataclass(frozen=True)
class OtherRuns:
    """Runs a training call takes networks or starting weights from (none by default)."""

    reuse: Path | None = None  # identical networks are taken from it as they are (--reuse)
    start: Path | None = None  # the networks trained here start from its weights (--fine-tune)


NO_OTHER_RUNS = OtherRuns()


def starting_weights(run_dir: Path | None, name: str) -> Checkpoint | None:
    """The checkpoint of ``name`` in ``run_dir`` that training starts from (None: none)."""
    if run_dir is None:
        return None
    path = run_dir / "checkpoints" / f"{name}.pt"
    if not path.is_file():
        raise UsageError(f"--base {run_dir}: has no {name}.pt to fine-tune; finish that run first")
    return load_checkpoint(path)


def init_output_bias(
    net: DualResNet, spec: NetSpec, train_labels: dict[str, np.ndarray], train_idx: np.ndarray
) -> None:
    """Start a binary classifier at its training label rate: output bias = log(p / (1 - p)).

    With the paper's learning rate (1e-4) a short run otherwise starts, and may end, on the
    wrong side of the majority class (a departure from the paper, which does not say).
    """
    if spec.target != "binary" or len(train_idx) == 0:
        return
    positive = train_labels[target_column(spec)][train_idx].astype(np.float64) > 0.5
    p = float(np.clip(positive.mean(), 0.01, 0.99))
    last = net.head[-1]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.bias.fill_(math.log(p / (1.0 - p)))
