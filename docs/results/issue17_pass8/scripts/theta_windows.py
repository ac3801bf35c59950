"""The recovery classifier θ of a run at an export's validation failure windows, per threshold.

    python docs/results/issue17_pass8/scripts/theta_windows.py SHARDS RUN

Prints dualres.train.failure_windows.window_report at thresholds 0.05-0.95 and the threshold
``recovery_threshold = none`` would choose (what dualres-train now reports for a θ it trains, here
for a θ trained before it did). The fovea is cut at the recorded gaze (no crop jitter).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from dualres.data.shards import columns as S
from dualres.train import failure_windows as fw
from dualres.train._batches import outputs
from dualres.train._setup import Context
from dualres.train.checkpoint import load_network
from dualres.train.config import RECOVERY_CLASSIFIER, network_specs
from dualres.train.data import LABEL_COLUMNS, ROW_COLUMNS, ShardSource, columns_for, read_columns
from dualres.train.offline_metrics import THRESHOLD_GRID
from dualres.train.run_config import load_run_config


def main(shards: Path, run: Path) -> None:
    torch.set_num_threads(1)
    config = load_run_config(run).train_config()
    spec = network_specs(config.__class__(**{**config.to_dict(), "networks": ()}))[
        RECOVERY_CLASSIFIER
    ]
    source = ShardSource(shards)
    labels = read_columns(source.dataset("val", [*LABEL_COLUMNS, *ROW_COLUMNS]))
    net, ckpt = load_network(run / "checkpoints" / f"{RECOVERY_CLASSIFIER}.pt")
    mean, std = torch.tensor(ckpt["action_mean"]), torch.tensor(ckpt["action_std"])
    ctx = Context(config, torch.device("cpu"), 0, 1, mean, std, lambda s: None)
    ds = source.dataset("val", columns_for(spec, net.use_proprio))
    out, _ = outputs(net, ds, np.arange(len(labels[S.STEP])), ctx)
    prob = torch.sigmoid(out.reshape(-1)).numpy()
    rows = (labels[S.EPISODE_INDEX], labels[S.STEP], labels[S.IS_FAILURE], labels[S.IS_RECOVERY])
    print(f"{run}: θ on {len(prob)} validation rows of {shards}")
    for t in THRESHOLD_GRID:
        r = fw.window_report(prob, *rows, t)
        found = round(r["detected_pct"] * r["windows"] / 100)
        print(
            f"P(failure) > {t:.2f}: {found}/{r['windows']} failure windows, median delay "
            f"{r['delay_median_steps']:.0f} steps; false starts in "
            f"{r['false_start_episodes_pct']:.1f} % of {r['episodes']} episodes "
            f"({r['false_start_rows']} rows)"
        )
    print(f"chosen (recovery_threshold = none): {fw.choose_threshold(prob, *rows)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
