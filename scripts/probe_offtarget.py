"""How often a run's gripper network closes on an off-target crop, on the validation rows.

    python scripts/probe_offtarget.py SHARDS RUN [RUN ...]

For every validation row of SHARDS whose gripper was open on the step before (a close could
begin) and that has a donor (dualres.train.offtarget.donor_rows: a row of the same demonstration
whose recorded gaze is at least one fovea width away), the run's gripper network
(``RUN/checkpoints/gripper.pt``) gives P(close) on the row's own crop (at the recorded gaze) and on
the donor's crop. Printed per run, at its decision threshold: the share of rows it closes on, for
the rows where the operator kept it open and for the rows where closing is right (the grasp
window and the onset, under the run's gripper_labels).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from dualres.data.shards import columns as S
from dualres.data.shards.dataset import ShardDataset
from dualres.data.vision.gaze import StereoGaze
from dualres.train import offtarget as ot
from dualres.train._offline import gripper_targets
from dualres.train.checkpoint import load_network
from dualres.train.config import TrainConfig


def probabilities(
    net: torch.nn.Module, ds: torch.utils.data.Dataset, rows: np.ndarray, columns: list[str]
) -> np.ndarray:
    out = []
    with torch.no_grad():
        for start in range(0, len(rows), 256):
            items = [ds[int(i)] for i in rows[start : start + 256]]
            batch = {c: torch.stack([torch.as_tensor(r[c]) for r in items]) for c in columns}
            out.append(torch.sigmoid(net(batch).reshape(-1)).numpy())
    return np.concatenate(out) if out else np.zeros(0)


def report(shards: Path, run: Path) -> dict[str, object]:
    net, ckpt = load_network(run / "checkpoints" / "gripper.pt")
    config = TrainConfig.from_dict(ckpt["config"])
    inputs = [S.FOVEA, *net.head_columns]
    ds = ShardDataset(shards, split="val", columns=[*inputs, S.GRIPPER])
    labels = {c: np.asarray(ds.labels(c)) for c in (S.EPISODE_INDEX, S.STEP, S.GRIPPER, S.PROPRIO)}
    labels[S.IS_FAILURE] = np.asarray(ds.labels(S.IS_FAILURE))
    target = gripper_targets(config, labels)
    target = labels[S.GRIPPER] if target is None else target
    previous = ot.previous_command(labels[S.EPISODE_INDEX], labels[S.STEP], labels[S.GRIPPER])
    donors = ot.donor_rows(
        labels[S.EPISODE_INDEX],
        StereoGaze.from_normalised(ds.labels(S.GAZE), ds.manifest.frame_size),
    )
    swapped = ot.OffTargetFovea(
        ds, fraction=1.0, seed=0, donors=donors, previous=previous, fixed=True
    )
    rows = np.flatnonzero((previous <= 0.5) & ~labels[S.IS_FAILURE].astype(bool))
    has_donor = np.array([donors[i].size > 0 for i in rows], bool)
    own = probabilities(net, ds, rows, inputs)
    off = probabilities(net, swapped, rows, inputs)
    threshold = float(ckpt.get("decision_threshold", 0.5))
    return ot.offtarget_report(own, off, has_donor, target[rows], threshold)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--json", action="store_true", help="one JSON object per run")
    args = parser.parse_args()
    for run in args.runs:
        r = report(args.shards, run)
        if args.json:
            print(json.dumps({"run": str(run), **r}))
            continue
        for name in ("open", "close"):
            part = r[name]
            assert isinstance(part, dict)
            print(
                f"{run}: {name} rows ({part['rows']}): closes on its own crop "
                f"{part['closes_own_pct']:.1f} %, on an off-target crop "
                f"{part['closes_off_target_pct']:.1f} % (threshold {r['threshold']:.2f})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
