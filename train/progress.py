"""How long a training run will take, said before it starts, and how far it is after each epoch.

The plan counts each network's training samples: its rows (the ones its row selection keeps)
times its epochs, an epoch capped at ``max_train_batches`` batches. The estimate before training
divides that by a rate measured on a 2-core CPU (``CPU_SAMPLES_PER_S``); after each epoch the
ETA divides what is left by the rate measured so far in this run. No torch here: dualres-train
prints the plan before the trainer is imported.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import NetSpec, TrainConfig

CPU_SAMPLES_PER_S = 540.0
"""Training samples per second of a fovea network (batch 64, 2 torch threads, a quiet 2-core
CPU; docs/DESIGN facts); periphery networks are faster, so estimates from it are upper bounds."""


@dataclass(frozen=True)
class NetworkPlan:
    """One network's share of a run: its rows and how many of them each epoch sees."""

    name: str
    rows: int  # training rows its row selection keeps
    per_epoch: int  # samples per epoch: rows, or max_train_batches x batch_size if fewer
    epochs: int

    @property
    def samples(self) -> int:
        return self.per_epoch * self.epochs


def plan_run(
    specs: Mapping[str, NetSpec], train_labels: dict[str, np.ndarray], config: TrainConfig
) -> list[NetworkPlan]:
    """Every network's plan, in training order, from the training split's label columns."""
    from .data import sample_mask

    cap = (
        config.max_train_batches * config.batch_size
        if config.max_train_batches is not None
        else None
    )
    plans = []
    for name, spec in specs.items():
        rows = int(np.count_nonzero(sample_mask(spec.samples, train_labels)))
        per_epoch = rows if cap is None else min(rows, cap)
        plans.append(NetworkPlan(name, rows, per_epoch if rows >= 2 else 0, config.epochs))
    return plans


def duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``2.5 h``: a duration for people."""
    if not math.isfinite(seconds):
        return "?"
    if seconds < 90:
        return f"{max(seconds, 1):.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_lines(plans: list[NetworkPlan], config: TrainConfig, profile: str) -> list[str]:
    """What dualres-train says before it trains: the work, and how long it takes here."""
    total = sum(p.samples for p in plans)
    cap = config.max_train_batches
    how = (
        f"each epoch at most {cap} batches of {config.batch_size} (--max-batches)"
        if cap is not None
        else "each epoch every row of the network"
    )
    lines = [
        f"dualres-train: plan ({profile} profile): {len(plans)} networks x {config.epochs} "
        f"epochs, {how}: {total:,} training samples; about "
        f"{duration(total / CPU_SAMPLES_PER_S)} at {CPU_SAMPLES_PER_S:.0f} samples/s "
        "(a 2-core CPU; early stopping can end sooner)"
    ]
    parts = [
        f"{p.name} {p.per_epoch}"
        + (f" of {p.rows}" if p.per_epoch != p.rows else "")
        + (" (left untrained: under 2 rows)" if p.rows < 2 else "")
        for p in plans
    ]
    lines.append(f"dualres-train: samples per epoch: {', '.join(parts)}")
    return lines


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

    def epoch_done(self, name: str, epoch: Mapping[str, Any]) -> str:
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
