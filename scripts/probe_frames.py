"""The gaze network's prediction on the first frame of held-out seeds, raw and as recorded.

    python scripts/probe_frames.py RUN [--seeds 100000-100007]

For each seed the simulator is reset and both frames rendered; RUN's gaze network
(``RUN/checkpoints/gaze.pt``) predicts the gaze from the raw frames and from the frames as
``dualres-sim record`` stores them (JPEG at the simulator's quality, decoded:
``dualres.train.sim_view.as_recorded``). Printed per seed: each prediction's left-eye error
against the operator's fixation target (``oracle_gaze``), px. The training shards hold JPEG frames;
``dualres-eval`` feeds raw ones unless ``--frames jpeg``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from dualres.data.shards import columns as S
from dualres.data.vision import network_input as ni
from dualres.data.vision.gaze import StereoGaze
from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.train import losses
from dualres.train.checkpoint import load_network
from dualres.train.sim_view import as_recorded, oracle_gaze


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument(
        "--seeds", default="100000-100007", help="FIRST-LAST (default: %(default)s)"
    )
    args = parser.parse_args()
    first, last = (int(v) for v in args.seeds.split("-"))
    net, ckpt = load_network(args.run / "checkpoints" / "gaze.pt")
    components = int(ckpt["model_args"]["mdn_components"])

    def left_eye(frames: list[np.ndarray]) -> np.ndarray:
        """The gaze network's point in the left image, px."""
        size = (frames[0].shape[1], frames[0].shape[0])
        batch = {S.PERIPHERY: torch.from_numpy(ni.periphery_stack(frames))[None]}
        if S.GRIPPER_STATE in net.head_columns:
            batch[S.GRIPPER_STATE] = torch.zeros(1)  # open at the first step
        with torch.no_grad():
            packed = losses.mdn_point(net(batch), components).numpy()[0]
        return StereoGaze.from_normalised(packed, size).left

    env = NeedleThreadingEnv(SimConfig())
    shifts = []
    try:
        for seed in range(first, last + 1):
            env.reset(seed)
            frames = list(env.render_stereo())
            target = oracle_gaze(env).left
            raw = left_eye(frames) - target
            recorded = [as_recorded(f, env.config.jpeg_quality) for f in frames]
            jpeg = left_eye(recorded) - target
            shifts.append(jpeg - raw)
            print(
                f"seed {seed}: left-eye error raw ({raw[0]:+.1f}, {raw[1]:+.1f}) px, "
                f"as recorded ({jpeg[0]:+.1f}, {jpeg[1]:+.1f}) px"
            )
    finally:
        env.close()
    shift = np.asarray(shifts)
    print(
        f"{len(shift)} seeds: the prediction moves by a median ({np.median(shift[:, 0]):+.1f}, "
        f"{np.median(shift[:, 1]):+.1f}) px from the raw frame to the recorded one"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
