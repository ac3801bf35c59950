"""Offline metrics of trained runs on one export's validation rows, side by side.

    python scripts/offline_report.py SHARDS RUN [RUN...] [--json FILE]

For each run: the slow and fast policies' normalised L1 per phase (dualres.train.phases) and the
gripper network's decision at the operator's close onsets (dualres.train.offline_metrics), at
0.5 and at the run's own decision threshold. Every run is measured on the same rows with the
fovea cut at the recorded gaze (no crop jitter: the oracle-gaze condition of rung R3), so the
figures compare runs whatever jitter each one trained with. Action errors are normalised by each
network's own training statistics (as its loss is).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dualres.data.shards import columns as S
from dualres.train import _offline
from dualres.train._setup import Context
from dualres.train.checkpoint import load_network
from dualres.train.config import FAST, GRIPPER, SLOW, network_specs
from dualres.train.data import (
    LABEL_COLUMNS,
    ROW_COLUMNS,
    ShardSource,
    columns_for,
    read_columns,
    sample_mask,
)
from dualres.train.run_config import load_run_config

NETWORKS = (SLOW, FAST, GRIPPER)


def measure(source: ShardSource, run: Path, labels: dict[str, np.ndarray]) -> dict[str, Any]:
    config = load_run_config(run).train_config()
    specs = network_specs(config.__class__(**{**config.to_dict(), "networks": ()}))
    out: dict[str, Any] = {}
    for name in NETWORKS:
        path = run / "checkpoints" / f"{name}.pt"
        if name not in specs or not path.is_file():
            continue
        net, ckpt = load_network(path)
        spec = specs[name]
        mean = torch.tensor(ckpt["action_mean"])
        std = torch.tensor(ckpt["action_std"])
        trained = config.__class__.from_dict(ckpt["config"]) if "config" in ckpt else config
        if name == GRIPPER:  # the run's own threshold, not re-chosen here
            trained = trained.__class__(
                **{**trained.to_dict(), "gripper_threshold": ckpt.get("decision_threshold", 0.5)}
            )
        ctx = Context(trained, torch.device("cpu"), 0, 1, mean, std, lambda s: None)
        ds = source.dataset("val", columns_for(spec, net.use_proprio))
        idx = np.flatnonzero(sample_mask(spec.samples, labels))
        out[name] = _offline.offline_metrics(net, spec, ds, idx, labels, ctx)
    return out


def _row(name: str, m: dict[str, Any]) -> str:
    parts = [f"{name:>28}"]
    for net in (SLOW, FAST):
        phases = m.get(net, {}).get("per_phase_l1", {})
        cells = " ".join(
            f"{p}={phases[p]['l1']:.3f}"
            for p in ("all", "home", "grasp", "lift", "align_insert", "reach", "transport")
            if p in phases
        )
        if cells:
            parts.append(f"{net}: {cells}")
    g = m.get(GRIPPER, {})
    if g:
        o, h = g["onsets"], g["onsets_at_0.5"]
        parts.append(
            f"gripper@0.5 on-time {h['detected_pct']:.0f}% early {h['early_pct']:.0f}% "
            f"missed {h['missed_pct']:.0f}% | @{g['decision_threshold']:.2f} on-time "
            f"{o['detected_pct']:.0f}% early {o['early_pct']:.0f}% missed {o['missed_pct']:.0f}%"
            f" | P(close) onset-1 {h['p_close_median'].get('onset-1', float('nan')):.2f}"
            f" onset {h['p_close_median'].get('onset', float('nan')):.2f}"
        )
    return "\n    ".join(parts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("shards", type=Path)
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    source = ShardSource(args.shards)
    labels = read_columns(source.dataset("val", [*LABEL_COLUMNS, S.ACTION, *ROW_COLUMNS]))
    results = {}
    for run in args.runs:
        results[run.name] = measure(source, run, labels)
        print(_row(run.name, results[run.name]), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
