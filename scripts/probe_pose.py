"""Does the gripper network read the hand's height? Its P(close) before each first close of a
rollout, recomputed with the logged pose and with the pose's height moved.

    python scripts/probe_pose.py RUN ROLLOUT.mcap... [--steps 8] [--dz-mm -5,5,20] [--json]

For each rollout of ``dualres-eval`` the run's gripper network is given, at the ``--steps``
steps up to the first close, what it saw then: the logged stereo frames, the fovea cut at the
logged ``/rollout/predicted_gaze``, the logged end-effector pose and the gripper open. Prints
P(close) as logged, as recomputed (the frames are stored as JPEG, so the two differ slightly),
and with the pose's z moved by each ``--dz-mm``. A network that reads the height gives another
P(close) when the hand is said to be 20 mm higher; one that does not gives the same.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from dualres.data.contract import ROLLOUT_BRANCH_TOPIC, ROLLOUT_GAZE_TOPIC
from dualres.data.io.episode import load_episode
from dualres.data.io.reader import LogReader
from dualres.data.shards import columns as S
from dualres.data.vision import image as vision
from dualres.data.vision import network_input as ni
from dualres.train.config import GRIPPER
from dualres.train.evaluate import Policy, load_policy


def probe(policy: Policy, path: Path, steps: int, dz_m: list[float]) -> dict[str, object]:
    episode = load_episode(path)
    with LogReader(path) as reader:
        gaze = [m[-1] for m in reader.iter_decoded([ROLLOUT_GAZE_TOPIC])]
        logged = [m[-1].get("gripper_prob") for m in reader.iter_decoded([ROLLOUT_BRANCH_TOPIC])]
    closed = np.flatnonzero(episode.gripper_command > 0.5)
    first = int(closed[0]) if closed.size else len(episode) - 1
    rows = []
    with episode.frames() as frames:
        for step in range(max(0, first - steps + 1), first + 1):
            left, right = frames[step]
            size = (left.shape[1], left.shape[0])
            g = gaze[step]
            point = np.r_[
                vision.normalize_gaze(np.array([g["left_x"], g["left_y"]]), size),
                vision.normalize_gaze(np.array([g["right_x"], g["right_y"]]), size),
            ]
            pair = [left, right][: policy.in_channels // 3]
            batch = {
                S.PERIPHERY: torch.from_numpy(ni.periphery_stack(pair))[None],
                S.FOVEA: torch.from_numpy(ni.crop_frames(pair, point, policy.fovea_size))[None],
                S.GRIPPER_STATE: torch.zeros(1),
            }
            pose = np.r_[episode.ee_position[step], episode.ee_orientation[step]]
            probs = []
            for dz in [0.0, *dz_m]:
                moved = pose.astype(np.float32)
                moved[2] += dz
                with torch.inference_mode():
                    logit = policy.nets[GRIPPER](
                        {**batch, S.PROPRIO: torch.from_numpy(moved)[None]}
                    )
                probs.append(round(float(torch.sigmoid(logit).reshape(-1)[0]), 3))
            rows.append(
                {
                    "step": step,
                    "z_mm": round(float(pose[2]) * 1000, 1),
                    "logged": logged[step],
                    "recomputed": probs[0],
                    "moved": dict(zip([f"{d * 1000:+g} mm" for d in dz_m], probs[1:], strict=True)),
                }
            )
    return {"rollout": path.name, "first_close_step": first if closed.size else None, "steps": rows}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, metavar="RUN")
    p.add_argument("rollouts", nargs="+", type=Path, metavar="ROLLOUT")
    p.add_argument("--steps", type=int, default=8, help="steps up to the first close (default 8)")
    p.add_argument("--dz-mm", default="-5,5,20", help="height offsets, mm (default -5,5,20)")
    p.add_argument("--json", action="store_true", help="print the probe as JSON")
    args = p.parse_args()
    policy = load_policy(args.run)
    if GRIPPER not in policy.nets or not policy.nets[GRIPPER].use_proprio:
        print(f"probe_pose: {args.run}: its gripper network does not see the pose", file=sys.stderr)
        return 2
    dz_m = [float(t) / 1000 for t in args.dz_mm.split(",") if t]
    out = [probe(policy, path, args.steps, dz_m) for path in args.rollouts]
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for r in out:
        print(f"{r['rollout']}: first close at step {r['first_close_step']}")
        for s in r["steps"]:  # type: ignore[attr-defined]
            moved = ", ".join(f"z{k} {v:.2f}" for k, v in s["moved"].items())
            print(
                f"  step {s['step']}: z {s['z_mm']} mm, P(close) logged {s['logged']:.2f}, "
                f"recomputed {s['recomputed']:.2f}; {moved}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
