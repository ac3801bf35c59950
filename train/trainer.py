"""The training loop: each of Algorithm 1's networks trained on the samples that concern it.

Read top to bottom: set up (devices, DDP), read the labels, then for every network build it,
run ``epochs`` passes with RAdam, evaluate on the validation split after each epoch, keep the
epoch with the lowest validation loss, checkpoint it, and measure it. Under ``torchrun`` each
process trains on its share of every network's batches (DistributedDataParallel; gloo on CPU,
nccl on CUDA); rank 0 writes the outputs.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal, TypedDict

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor
from torch.optim.lr_scheduler import LRScheduler
from torch.utils.data import DataLoader, Dataset

from dualres.data.errors import ContractError
from dualres.data.shards import columns as S

from . import losses
from ._batches import batch_loss, make_loader, mean_loss, network_metrics, to_device
from ._epochs import best_epoch, lr_schedule, stop_early
from ._network_setup import (
    NO_OTHER_RUNS,
    OtherRuns,
    attach_jitter,
    init_output_bias,
    make_jitter,
    network_args,
    network_context,
    network_seed,
    reusable_checkpoint,
    starting_weights,
)
from ._offline import Rows, gripper_datasets, offline_metrics
from ._setup import (
    Context,
    Log,
    _plain,
    _stderr,
    action_normalisation,
    check_manifest,
    check_rows,
    resolve_device,
    setup_distributed,
    write_json,
)
from .checkpoint import (
    PROGRESS_SUFFIX,
    Checkpoint,
    check_same_config,
    load_checkpoint,
    load_progress,
    save_checkpoint,
    save_progress,
    with_kept_networks,
)
from .choices import ALGORITHM1_THRESHOLD, Classifier
from .config import BOTH, FOVEA, NetSpec, TrainConfig, network_specs
from .data import (
    LABEL_COLUMNS,
    ROW_COLUMNS,
    SampleSource,
    columns_for,
    input_shapes,
    policy_rows,
    read_columns,
    target_column,
)
from .fovea_jitter import FoveaJitter
from .gaze_refine import training_jitter
from .macs import macs_versus_full
from .networks import DualResNet, ModelArgs, build_network
from .progress import Progress
from .records import EpochRecord, NetworkMetrics, TrainMetrics

# ---------------------------------------------------------------------------------------------
# the loop


class TrainedNetwork(TypedDict):
    """What :func:`train_network` returns."""

    best_epoch: int  # 1-based; 0: left untrained
    history: list[EpochRecord]
    state: dict[str, Tensor]  # the kept epoch's state_dict


def train_network(  # the data: a network trains on rows train_idx / val_idx of its datasets
    name: str,
    spec: NetSpec,
    net: DualResNet,
    ctx: Context,
    *,
    data: tuple[Dataset[dict[str, Tensor]], Dataset[dict[str, Tensor]], np.ndarray, np.ndarray],
    on_epoch: Callable[[int], None] | None = None,
    progress_path: Path | None = None,
) -> TrainedNetwork:
    """Train one network on ``data`` = (train_ds, val_ds, train_idx, val_idx); returns its best
    state, epoch and loss history.

    With ``early_stopping_patience`` > 0 it stops after that many epochs without a lower
    selection loss. ``on_epoch(epoch)`` runs before each epoch (the crop jitter's stream).
    ``progress_path``: after every epoch the network's whole training state (weights, optimizer,
    schedule, history, best state) is written there, and a call that finds it there continues
    from the next epoch; the result equals an uninterrupted run's."""
    train_ds, val_ds, train_idx, val_idx = data
    cfg = ctx.config
    net.to(ctx.device)
    model: torch.nn.Module = net
    if ctx.world > 1:
        model = torch.nn.parallel.DistributedDataParallel(net)
    optimizer = torch.optim.RAdam(
        net.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay
    )
    schedule = lr_schedule(optimizer, cfg)
    val_loader = make_loader(val_ds, val_idx, ctx, shuffle=False)
    history, best_state, start = _continued(name, net, optimizer, schedule, ctx, progress_path)
    for epoch in range(start, cfg.epochs):
        if start and epoch == start and stop_early(name, history, epoch - 1, ctx, quiet=True):
            break
        if on_epoch is not None:
            on_epoch(epoch)
        t0 = time.perf_counter()
        net.train()
        loader = make_loader(train_ds, train_idx, ctx, shuffle=True, epoch=epoch)
        train_loss, seen = _train_epoch(model, spec, loader, optimizer, ctx)
        val_loss = mean_loss(net, spec, val_loader, ctx, cfg.max_val_batches)
        if schedule is not None:
            schedule.step()
        selection = val_loss if len(val_idx) else train_loss  # no validation rows: train loss
        history.append(
            {
                "epoch": epoch + 1,
                "train_loss": train_loss,
                "val_loss": val_loss,
                "selection_loss": selection,
                "samples": seen * ctx.world,
                "seconds": time.perf_counter() - t0,
                "learning_rate": optimizer.param_groups[0]["lr"],
            }
        )
        # keep the best
        is_best = best_epoch([h["selection_loss"] for h in history]) == epoch
        if is_best or best_state is None:
            best_state = copy.deepcopy(net.state_dict())
        if ctx.rank == 0:
            ctx.log(
                f"[{name}] epoch {epoch + 1}/{cfg.epochs} train {train_loss:.4f} "
                f"val {val_loss:.4f}{' *' if is_best else ''} "
                f"({history[-1]['seconds']:.1f} s, {seen * ctx.world} samples)"
                + (ctx.progress.epoch_done(name, history[-1]) if ctx.progress else "")
            )
            if progress_path is not None:  # checkpoint the epoch
                save_progress(
                    progress_path,
                    net=net,
                    optimizer=optimizer,
                    schedule=schedule,
                    history=history,
                    best_state=best_state,
                    config=cfg.to_dict(),
                )
        if stop_early(name, history, epoch, ctx):
            break
    chosen = best_epoch([h["selection_loss"] for h in history])
    chosen = chosen if chosen >= 0 else 0  # every loss NaN: the first state was kept
    assert best_state is not None  # the loop ran an epoch, or the epoch checkpoint held one
    net.load_state_dict(best_state)
    return {"best_epoch": chosen + 1, "history": history, "state": best_state}


def _continued(
    name: str,
    net: DualResNet,
    optimizer: torch.optim.Optimizer,
    schedule: LRScheduler | None,
    ctx: Context,
    progress_path: Path | None,
) -> tuple[list[EpochRecord], dict[str, Tensor] | None, int]:
    """(history, best state, epochs done) of an interrupted network, restored into ``net``,
    ``optimizer`` and ``schedule``; a fresh start when there is no epoch checkpoint."""
    if progress_path is None or not progress_path.is_file():
        return [], None, 0
    history, best_state, done = load_progress(
        progress_path, net, optimizer, schedule, ctx.config.to_dict()
    )
    if ctx.rank == 0:
        ctx.log(f"[{name}] continuing after epoch {done} ({progress_path})")
    return history, best_state, done


def _train_epoch(
    model: torch.nn.Module,
    spec: NetSpec,
    loader: DataLoader[dict[str, Tensor]],
    optimizer: torch.optim.Optimizer,
    ctx: Context,
) -> tuple[float, int]:
    """One pass over ``loader`` (at most ``max_train_batches``): (mean loss, samples seen)."""
    cfg = ctx.config
    total, seen = 0.0, 0
    for i, batch in enumerate(loader):
        if cfg.max_train_batches is not None and i >= cfg.max_train_batches:
            break
        batch = to_device(batch, ctx.device)
        n = len(batch[target_column(spec)])
        if n < 2:  # batch norm cannot train on one sample
            continue
        loss = batch_loss(model, spec, batch, ctx, aux=True)  # type: ignore[arg-type]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        optimizer.step()
        total += loss.item() * n
        seen += n
    return (total / seen if seen else math.nan), seen


@dataclasses.dataclass
class _Run:
    """What every network of one ``train`` call shares."""

    source: SampleSource
    config: TrainConfig
    run_dir: Path
    ctx: Context
    labels: dict[str, dict[str, np.ndarray]]  # split -> label columns of every row
    in_channels: int
    hw: dict[str, tuple[int, int]]  # input column -> (height, width)
    jitter: FoveaJitter | None = None  # made once, when the first fovea network needs it


def train(
    source: SampleSource,
    config: TrainConfig,
    run_dir: Path,
    *,
    device: str = "auto",
    resume: bool = False,
    other: OtherRuns = NO_OTHER_RUNS,
    log: Log = _stderr,
    progress: Progress | None = None,
) -> TrainMetrics:
    """Train every network the config needs; write checkpoints/, config.json, metrics.json.

    ``other.reuse``: a run on the same shards; a network whose model arguments and training
    config equal that run's (ablations share most networks) is taken from it as it is.
    ``other.start``: a run whose checkpoints the networks trained here start from (with their
    model arguments and action normalisation: ``dualres-train --base RUN --fine-tune``)."""
    t_start = time.perf_counter()
    dev = resolve_device(device)
    rank, world, dev = setup_distributed(dev)
    if config.threads:
        torch.set_num_threads(config.threads)
    check_manifest(source, config)
    specs = network_specs(config)
    run = _prepare(source, config, run_dir, device=dev, rank=rank, world=world, log=log)
    run.ctx.progress = progress  # the ETA after each epoch (train/progress.py)
    if rank == 0:
        counts = {s: len(run.labels[s][S.IS_FAST]) for s in ("train", "val")}
        log(
            f"dualres-train: {source.origin}: {counts['train']} train / {counts['val']} val "
            f"samples, ablation {config.ablation}, {len(specs)} networks, device {dev}"
            + (f", {world} processes" if world > 1 else "")
        )
    results: dict[str, NetworkMetrics] = {}
    for name, spec in specs.items():
        start = starting_weights(other.start, name)
        args = network_args(spec, run.in_channels, run.hw, config, run.labels["train"])
        args = args if start is None else start["model_args"]
        earlier = _earlier_result(run, name, args, resume=resume, reuse_from=other.reuse)
        results[name] = earlier if earlier is not None else _train_one(run, name, spec, args, start)
    results = with_kept_networks(run_dir, config, results)  # and the ones trained before
    summary: TrainMetrics = {
        "ablation": config.ablation,
        "source": source.origin,
        "samples": {s: int(len(run.labels[s][S.IS_FAST])) for s in ("train", "val")},
        "networks": results,
        "macs": macs_versus_full(config, run.in_channels, run.hw),
        "wall_clock_s": time.perf_counter() - t_start,
        "processes": world,
        "device": str(dev),
        "action_mean": run.ctx.action_mean.tolist(),
        "action_std": run.ctx.action_std.tolist(),
        "fovea_jitter": run.jitter.describe() if run.jitter is not None else None,
    }
    if rank == 0:
        write_json(run_dir / "metrics.json", _plain(summary))
    if world > 1:
        dist.barrier()
    return summary


def _prepare(
    source: SampleSource,
    config: TrainConfig,
    run_dir: Path,
    *,
    device: torch.device,
    rank: int,
    world: int,
    log: Log,
) -> _Run:
    """Read every row's labels, check them against the manifest, normalise, find the inputs."""
    labels = {
        split: read_columns(source.dataset(split, [*LABEL_COLUMNS, S.ACTION, *ROW_COLUMNS]))
        for split in ("train", "val")
    }
    check_rows(source, labels)
    if len(labels["train"].get(S.IS_FAST, [])) == 0:
        raise ContractError(f"{source.origin}: the training split has no rows; export more logs")
    mean, std = action_normalisation(source, labels["train"][S.ACTION])
    ctx = Context(config, device, rank, world, mean.to(device), std.to(device), log)
    channels, hw = input_shapes(source, config)
    return _Run(source, config, run_dir, ctx, labels, channels, hw)


def _earlier_result(
    run: _Run,
    name: str,
    args: ModelArgs,
    *,
    resume: bool,
    reuse_from: Path | None,
) -> NetworkMetrics | None:
    """The metrics of ``name`` when it need not train: finished by the run being resumed, or
    identical in ``reuse_from`` (then copied here); None when it must train."""
    config, rank, log = run.config, run.ctx.rank, run.ctx.log
    ckpt_path = run.run_dir / "checkpoints" / f"{name}.pt"
    if resume and ckpt_path.exists():  # finished earlier: keep it
        ckpt = load_checkpoint(ckpt_path)
        check_same_config(ckpt_path, ckpt, config.to_dict())
        if rank == 0:  # killed between its last checkpoint and removing its epoch checkpoint
            ckpt_path.with_suffix(PROGRESS_SUFFIX).unlink(missing_ok=True)
        if rank == 0:
            epochs = ckpt.get("config", {}).get("epochs", config.epochs)
            log(f"[{name}] resumed from {ckpt_path} (best epoch {ckpt['epoch']} of {epochs})")
        return ckpt["metrics"]
    if reuse_from is None:
        return None
    own = config.for_network(name)
    reused = reusable_checkpoint(reuse_from, name, args, own, run.source)
    if reused is None:
        return None
    if rank == 0:
        save_checkpoint(ckpt_path, {**reused, "config": own.to_dict()})
        log(f"[{name}] reused from {reuse_from} (same network, rows and config)")
    return reused["metrics"]


def _stereo_prior(source: SampleSource, rows: np.ndarray) -> list[float]:
    """The gaze decoding's stereo prior from the recorded gaze of the gaze network's rows."""
    return losses.stereo_prior(read_columns(source.dataset("train", [S.GAZE]))[S.GAZE][rows])


def _network_data(
    run: _Run, name: str, spec: NetSpec, seed: int
) -> tuple[Rows, Rows, dict[str, np.ndarray], Callable[[int], None] | None]:
    """A network's training and validation datasets (its columns; its crops displaced by the
    run's jitter, or by its own for gaze_refine; the gripper's targets and off-target crops),
    its training labels, and what runs before each epoch (the crop streams)."""
    config, ctx, labels, log = run.config, run.ctx, run.labels, run.ctx.log
    cols = columns_for(
        spec,
        config.uses_proprio(name),
        config.uses_aux_state(name),
        config.uses_fovea_position(name),
        config.uses_gripper_state(name),
    )
    train_ds, val_ds = run.source.dataset("train", cols), run.source.dataset("val", cols)
    on_epoch: Callable[[int], None] | None = None
    if spec.input in (FOVEA, BOTH):
        if spec.crops_its_own_displacements:  # gaze_refine
            jitter = training_jitter(config.gaze_refine_jitter_px, seed, run.source)
        else:  # the run's one distribution, made when the first fovea network needs it
            shared = run.jitter or make_jitter(run.source, config, run.run_dir, ctx, labels, log)
            run.jitter = jitter = shared
        attach_jitter(jitter, train_ds, val_ds)
        on_epoch = lambda epoch: jitter.start_epoch(seed, epoch)  # noqa: E731
    train_labels = labels["train"]
    if spec.decision is Classifier.GRIPPER_CLOSE:  # the grasp window's targets and the
        # off-target crops, when the config asks for them
        frame = run.source.manifest.frame_size
        train_ds, val_ds, train_labels, on_epoch = gripper_datasets(
            config, labels, (train_ds, val_ds), frame, seed, on_epoch
        )
    return train_ds, val_ds, train_labels, on_epoch


def _train_one(
    run: _Run, name: str, spec: NetSpec, args: ModelArgs, start: Checkpoint | None = None
) -> NetworkMetrics:
    """Train, measure and checkpoint one network (from ``start``'s weights when given);
    returns its metrics."""
    config, ctx, labels, log = run.config, run.ctx, run.labels, run.ctx.log
    seed = network_seed(config.seed, name)
    train_ds, val_ds, train_labels, on_epoch = _network_data(run, name, spec, seed)
    train_idx = np.flatnonzero(policy_rows(config, spec, labels["train"]))
    val_idx = np.flatnonzero(policy_rows(config, spec, labels["val"]))
    torch.manual_seed(seed)
    net = build_network(args)
    own = config.for_network(name)  # its epochs, schedule and patience
    net_ctx = dataclasses.replace(
        network_context(ctx, spec, labels["train"][S.ACTION][train_idx]), seed=seed, config=own
    )
    if start is None:
        init_output_bias(net, spec, train_labels, train_idx)
    else:
        net.load_state_dict(start["model"])
        net_ctx = dataclasses.replace(
            net_ctx,
            action_mean=torch.tensor(start["action_mean"], dtype=torch.float32, device=ctx.device),
            action_std=torch.tensor(start["action_std"], dtype=torch.float32, device=ctx.device),
        )
    if ctx.rank == 0 and len(val_idx) == 0:
        log(
            f"[{name}] warning: no validation rows ({spec.samples}); the best epoch is chosen "
            "on the training loss and no validation metric is reported. Export more episodes "
            "or a larger --val-fraction"
        )
    checkpoint_path = run.run_dir / "checkpoints" / f"{name}.pt"
    progress_path = checkpoint_path.with_suffix(PROGRESS_SUFFIX)
    if len(train_idx) < 2:
        if ctx.rank == 0:
            log(
                f"[{name}] only {len(train_idx)} training samples ({spec.samples}): "
                "left untrained; record more episodes"
            )
        out: TrainedNetwork = {"best_epoch": 0, "history": [], "state": net.state_dict()}
    else:
        data = (train_ds, val_ds, train_idx, val_idx)
        out = train_network(
            name, spec, net, net_ctx, data=data, on_epoch=on_epoch, progress_path=progress_path
        )

    # measure the chosen epoch (on at most metrics_max_samples random rows per split)
    metrics: NetworkMetrics = {
        "samples_train": int(len(train_idx)),
        "samples_val": int(len(val_idx)),
        "best_epoch": out["best_epoch"],
        "val_loss": out["history"][out["best_epoch"] - 1]["val_loss"]
        if out["history"]
        else math.nan,
        "history": out["history"],
    }
    rng = np.random.default_rng(config.seed)
    split: Literal["train", "val"]
    for split, ds, idx in (("train", train_ds, train_idx), ("val", val_ds, val_idx)):
        if len(idx):
            picked = rng.permutation(idx)[: config.metrics_max_samples or len(idx)]
            loader = make_loader(ds, np.sort(picked), ctx, shuffle=False)
            metrics[split] = network_metrics(net, spec, loader, net_ctx, None)
    frame = run.source.manifest.frame_size
    offline = offline_metrics(net, spec, val_ds, val_idx, labels["val"], net_ctx, frame_size=frame)
    metrics = {**metrics, **offline}
    if ctx.rank == 0:  # checkpoint the best
        save_checkpoint(
            checkpoint_path,
            {
                "model": {k: v.detach().cpu() for k, v in out["state"].items()},
                "model_args": args,
                "config": own.to_dict(),
                "network": name,
                "epoch": out["best_epoch"],
                "metrics": _plain(metrics),
                "action_mean": net_ctx.action_mean.cpu().tolist(),
                "action_std": net_ctx.action_std.cpu().tolist(),
                # a classifier's threshold: the one chosen on validation, else Algorithm 1's
                **(
                    {"decision_threshold": metrics.get("decision_threshold", ALGORITHM1_THRESHOLD)}
                    if spec.decision is not None
                    else {}
                ),
                **(
                    {"stereo_prior": _stereo_prior(run.source, train_idx)}
                    if spec.target == "mdn"
                    else {}
                ),
            },
        )
        progress_path.unlink(missing_ok=True)  # the network is done
    return metrics
