"""The gaze predictor's error on the validation rows, in full-resolution pixels of the left image.

    python scripts/gaze_error.py SHARDS RUN [RUN ...]

For each run, its gaze network (``RUN/checkpoints/gaze.pt``) predicts the gaze of every validation
row of SHARDS from the periphery; the distance to the recorded left-eye gaze is summarised as the
median and 90th percentile over all rows, the first 10 steps of each demonstration (the reach,
where the hand is far from the thread) and the rest. Table III's per-axis medians are in each
run's metrics.json; this is the Euclidean error closed loop feels.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from dualres.data.shards import columns as S
from dualres.data.shards.dataset import ShardDataset
from dualres.train import losses
from dualres.train.checkpoint import load_network


def errors_px(shards: Path, run: Path, stereo: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(left-eye error per validation row in px, the row's step); ``stereo``: decoded with the
    gaze checkpoint's stereo prior (gaze_decoding "stereo")."""
    net, ckpt = load_network(run / "checkpoints" / "gaze.pt")
    inputs = [S.PERIPHERY, *net.head_columns]  # e.g. the gripper state, when it was trained so
    ds = ShardDataset(shards, split="val", columns=[*inputs, S.GAZE, S.STEP])
    width, height = ds.manifest.frame_size
    components = int(ckpt["model_args"]["mdn_components"])
    prior = ckpt["stereo_prior"] if stereo else None
    net.eval()
    predicted = []
    with torch.no_grad():
        for start in range(0, len(ds), 256):
            rows = [ds[i] for i in range(start, min(start + 256, len(ds)))]
            out = net({c: torch.stack([r[c] for r in rows]) for c in inputs})
            predicted.append(losses.mdn_point(out, components, prior).numpy())
    gaze = np.asarray(ds.labels(S.GAZE))
    delta = (np.concatenate(predicted)[:, :2] - gaze[:, :2]) / 2.0 * np.array([width, height])
    return np.linalg.norm(delta, axis=1), np.asarray(ds.labels(S.STEP))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument(
        "--stereo", action="store_true", help="decode both eyes together (gaze_decoding stereo)"
    )
    args = parser.parse_args()
    for run in args.runs:
        err, step = errors_px(args.shards, run, args.stereo)
        for name, rows in (
            ("all", step >= 0),
            ("steps < 10", step < 10),
            ("steps >= 10", step >= 10),
        ):
            print(
                f"{run}: {name}: {int(rows.sum())} rows, median {np.median(err[rows]):.1f} px, "
                f"90th percentile {np.percentile(err[rows], 90):.1f} px"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
