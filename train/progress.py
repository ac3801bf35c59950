"""How long a training run will take, said before it starts, and how far it is after each epoch.

The plan counts each network's samples: its rows (the ones its row selection keeps) times its
epochs, an epoch capped at ``max_train_batches`` batches, plus the validation rows it is scored on
after every epoch (capped at ``max_val_batches``). The estimate before training divides them by
the rates the committed run measured (``SAMPLES_PER_S``), slowed by how many times the committed
network's MACs a network of a larger input has (``REFERENCE_GMACS``: the 1280x720 networks of
Table I (b)), adds a set-up cost per epoch, and scales by how busy the machine is now (load
average per core, when above 1); after each epoch the ETA divides what is left by the rate
measured so far in this run. No torch here.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dualres.data.cli.timing import duration

from .config import NetSpec, TrainConfig
from .records import EpochRecord

SAMPLES_PER_S = {
    "spatial_softmax": 150.0,
    "conv_blocks": 300.0,
    "both": 100.0,
    "state_mlp": 10_000.0,
}
"""Samples (training and validation) per second of an epoch, by trunk: the metrics.json of the run
committed before the gripper's off-target crops (git 37c0cca: models/proposed/metrics.json; the
sim budget, batch 64, 1 torch thread, 2-core CPU): gaze 151 and fast 147 (periphery), the fovea
networks 266-405; "both" (two trunks) is a guess below either. "state_mlp" (the privileged_state
ablation's MLP over the 22 state values): its run on 240 logs with the recipe of
experiments/reports/privileged_state (1 torch thread, beside another training) trained
10,400-20,700 samples/s per network, 177 s in all, where the plan had said 26.5 h at the
slowest image rate."""
REFERENCE_GMACS = {"spatial_softmax": 0.0536, "conv_blocks": 0.0121, "both": 0.0657}
"""G MACs of one forward pass of the networks SAMPLES_PER_S was measured on, by trunk: the
committed run's (models/proposed/metrics.json, ``macs.per_network_gmacs``: gaze and fast 0.0536,
the fovea networks 0.0121; "both" their sum). A network with more MACs is planned that many times
slower; one with fewer at the same rate (its epochs are not bound by the arithmetic)."""
EPOCH_SETUP_S = 0.1
"""Seconds per epoch beyond its samples (loaders, the checkpoint of the best state): the demo's
quick run on a quiet 2-core CPU spent 0.03 s on the 8-sample recovery_steps epochs (demo_out/run
metrics.json); the plan said 1.8x the real time with 0.5 s (bench/bench_train_estimate.py)."""


@dataclass(frozen=True)
class NetworkPlan:
    """One network's share of a run: its rows and how many of them each epoch sees."""

    name: str
    rows: int  # training rows its row selection keeps
    per_epoch: int  # samples per training epoch: its full batches, at most max_train_batches
    epochs: int
    val_per_epoch: int = 0  # validation rows scored after each epoch
    trunk: str = "conv_blocks"  # NetSpec.trunk: which rate applies
    gmacs: float | None = None  # G MACs of one forward pass; None: the reference network's

    @property
    def samples(self) -> int:
        return self.per_epoch * self.epochs

    def slowdown(self) -> float:
        """How many times slower than the rate measured on the committed network (its MACs
        over the reference network's; 1 for as many or fewer)."""
        reference = REFERENCE_GMACS.get(self.trunk)
        if self.gmacs is None or reference is None:
            return 1.0
        return max(1.0, self.gmacs / reference)

    def seconds(self) -> float:
        """Its duration on a quiet 2-core CPU (SAMPLES_PER_S, EPOCH_SETUP_S)."""
        if not self.per_epoch:
            return 0.0
        rate = SAMPLES_PER_S.get(self.trunk, min(SAMPLES_PER_S.values())) / self.slowdown()
        return self.epochs * ((self.per_epoch + self.val_per_epoch) / rate + EPOCH_SETUP_S)


def _capped(rows: int, batches: int | None, batch_size: int) -> int:
    return rows if batches is None else min(rows, batches * batch_size)


def _trained_per_epoch(rows: int, batches: int | None, batch_size: int) -> int:
    """Samples a training epoch sees: full batches only once there is more than one (the
    loader drops the last partial batch), at most ``batches`` of them."""
    if rows <= batch_size:
        return rows
    full = rows // batch_size
    return (full if batches is None else min(full, batches)) * batch_size


def plan_run(
    specs: Mapping[str, NetSpec],
    labels: Mapping[str, dict[str, np.ndarray]],
    config: TrainConfig,
    gmacs: Mapping[str, float] | None = None,
) -> list[NetworkPlan]:
    """Every network's plan, in training order, from the label columns of each split (and each
    network's G MACs per forward pass, where known)."""
    from .data import sample_mask

    plans = []
    for name, spec in specs.items():
        rows = int(np.count_nonzero(sample_mask(spec.samples, labels["train"])))
        val = labels.get("val") or {}
        val_rows = int(np.count_nonzero(sample_mask(spec.samples, val))) if val else 0
        per_epoch = _trained_per_epoch(rows, config.max_train_batches, config.batch_size)
        plans.append(
            NetworkPlan(
                name,
                rows,
                per_epoch if rows >= 2 else 0,
                config.for_network(name).epochs,
                val_per_epoch=_capped(val_rows, config.max_val_batches, config.batch_size),
                trunk=spec.trunk,
                gmacs=None if gmacs is None else gmacs.get(name),
            )
        )
    return plans


def load_per_core() -> float:
    """The 1-minute load average per CPU core (1.0 where it cannot be read)."""
    try:
        return os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        return 1.0


def estimate_s(plans: list[NetworkPlan], load: float = 1.0) -> float:
    """Seconds the plans take: quiet-machine seconds times the load per core when above 1."""
    return sum(p.seconds() for p in plans) * max(load, 1.0)


def plan_lines(plans: list[NetworkPlan], config: TrainConfig, preset: str) -> list[str]:
    """What dualres-train says before it trains: the work, and how long it takes here."""
    total = sum(p.samples for p in plans)
    cap = config.max_train_batches
    how = (
        f"each epoch at most {cap} batches of {config.batch_size} (--max-batches)"
        if cap is not None
        else "each epoch every row of the network"
    )
    load = load_per_core()
    busy = f", x{load:.1f} for this machine's load now" if load > 1 else ""
    slower = sorted({round(p.slowdown()) for p in plans if p.slowdown() > 1.0})
    if slower:
        span = f"{slower[0]}" if len(slower) == 1 else f"{slower[0]}-{slower[-1]}"
        busy = f", x{span} for the networks' MACs{busy}"
    lines = [
        f"dualres-train: plan ({preset} preset): {len(plans)} networks x {_epochs(plans)} "
        f"epochs, {how}: {total:,} training samples; about {duration(estimate_s(plans, load))} "
        f"(the committed run's rates on a 2-core CPU{busy}; early stopping can end sooner)"
    ]
    parts = [
        f"{p.name} {p.per_epoch}"
        + (f" of {p.rows}" if p.per_epoch != p.rows else "")
        + (" (left untrained: under 2 rows)" if p.rows < 2 else "")
        for p in plans
    ]
    lines.append(f"dualres-train: samples per epoch: {', '.join(parts)}")
    return lines


def _epochs(plans: list[NetworkPlan]) -> str:
    """``8``, or ``8-20`` when the networks train for different numbers of epochs."""
    counts = sorted({p.epochs for p in plans})
    return str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}" if counts else "0"


class Progress:
    """The share of the plan done after each epoch, and the time left at this run's rate.

    Networks train in plan order, so an epoch of network B means every network before B is
    finished (trained, stopped early, resumed or reused)."""

    def __init__(self, plans: list[NetworkPlan]) -> None:
        self.plans = plans
        self.order = [p.name for p in plans]
        self.epochs_done = {p.name: 0 for p in plans}
        self.finished: set[str] = set()
        self.samples_seen = 0
        self.seconds = 0.0

    def _left(self) -> int:
        return sum(
            p.per_epoch * max(p.epochs - self.epochs_done[p.name], 0)
            for p in self.plans
            if p.name not in self.finished
        )

    def epoch_done(self, name: str, epoch: EpochRecord) -> str:
        """``; 40 % done, about 3 min left``: the suffix of an epoch's line (``epoch`` is its
        history entry: ``samples`` and ``seconds``)."""
        if name not in self.epochs_done:
            return ""
        self.finished.update(self.order[: self.order.index(name)])
        self.epochs_done[name] += 1
        self.samples_seen += int(epoch.get("samples", 0))
        self.seconds += float(epoch.get("seconds", 0.0))
        left = self._left()
        total = sum(p.samples for p in self.plans)
        done = 1.0 - left / total if total else 1.0
        rate = self.samples_seen / self.seconds if self.seconds > 0 else math.nan
        eta = duration(left / rate) if rate > 0 else "?"
        return f"; {100 * done:.0f} % of the plan, about {eta} left"
