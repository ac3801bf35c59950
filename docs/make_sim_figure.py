"""Write docs/img/sim_frame_fovea.png: a recorded simulator frame with the gaze point and the
142x120 fovea box, next to the fovea at full resolution and the 128x72 periphery.

    python docs/make_sim_figure.py [--seed 0] [--out docs/img/sim_frame_fovea.png]

It records one episode at 1280x720 into a temporary folder, takes the left frame of the first
threading attempt, and exits with status 1 if the needle's eye does not project inside the fovea.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from dualres.data.io.episode import load_episode
from dualres.data.vision.image import fovea_origin, foveate, periphery
from dualres.sim.config import SimConfig
from dualres.sim.gaze import CameraView
from dualres.sim.record import record_episode
from dualres.sim.scene import SceneLayout, camera_poses

FOVEA_W, FOVEA_H = 142, 120
PERIPHERY_W, PERIPHERY_H = 128, 72
GREEN = (0, 220, 0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "img" / "sim_frame_fovea.png"
    )
    args = parser.parse_args()
    config = SimConfig()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "episode.mcap"
        record_episode(log, args.seed, config)
        episode = load_episode(log)
        attempt_ns = next(e.log_time_ns for e in episode.events if e.kind == "thread_attempt")
        step = episode.step_of(attempt_ns)
        with episode.frames() as frames:
            left, _ = frames[step]
    gaze = episode.gaze_left[step]
    layout = SceneLayout.sample(np.random.default_rng(args.seed))
    left_pos, _, rot = camera_poses(config)
    eye_px = CameraView(episode.left_calibration, left_pos, rot).project(layout.eye_center)
    assert eye_px is not None and episode.left_calibration is not None
    # the crop and the periphery exactly as dualres-export makes them
    x0, y0 = fovea_origin(gaze, (left.shape[1], left.shape[0]), (FOVEA_W, FOVEA_H))
    inside = x0 <= eye_px[0] < x0 + FOVEA_W and y0 <= eye_px[1] < y0 + FOVEA_H
    fovea = foveate(left, gaze, (FOVEA_W, FOVEA_H)).copy()
    low_res = periphery(left, (PERIPHERY_W, PERIPHERY_H))

    frame = left.copy()
    cv2.rectangle(frame, (x0, y0), (x0 + FOVEA_W, y0 + FOVEA_H), GREEN, 2)
    cv2.circle(frame, (int(gaze[0]), int(gaze[1])), 5, GREEN, -1)
    side_w = 3 * FOVEA_W
    fovea_big = cv2.resize(fovea, (side_w, 3 * FOVEA_H), interpolation=cv2.INTER_NEAREST)
    # the fovea's region as seen in the 128x72 periphery, magnified to the same scale
    sx, sy = PERIPHERY_W / left.shape[1], PERIPHERY_H / left.shape[0]
    px0, py0 = int(x0 * sx), int(y0 * sy)
    pw, ph = max(1, round(FOVEA_W * sx)), max(1, round(FOVEA_H * sy))
    low = low_res[max(py0, 0) : py0 + ph, max(px0, 0) : px0 + pw]
    low_big = cv2.resize(low, (side_w, 3 * FOVEA_H), interpolation=cv2.INTER_NEAREST)
    column = np.concatenate([fovea_big, low_big], axis=0)
    out = np.concatenate([frame, np.full((left.shape[0], 8, 3), 255, np.uint8), column], axis=1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(
        out,
        f"seed {args.seed}, step {step}: gaze + 142x120 fovea",
        (12, 30),
        font,
        0.8,
        (255, 255, 255),
        2,
    )
    x_text = left.shape[1] + 20
    cv2.putText(out, "fovea, full resolution (x3)", (x_text, 28), font, 0.7, (255, 255, 255), 2)
    cv2.putText(
        out,
        "same region at 128x72 (x30)",
        (x_text, left.shape[0] - 3 * FOVEA_H + 28),
        font,
        0.7,
        (255, 255, 255),
        2,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(out, cv2.COLOR_RGB2BGR))
    print(
        f"{args.out}: step {step}, gaze ({gaze[0]:.1f}, {gaze[1]:.1f}) px, needle eye at "
        f"({eye_px[0]:.1f}, {eye_px[1]:.1f}) px, inside the fovea: {inside}"
    )
    return 0 if inside else 1


if __name__ == "__main__":
    sys.exit(main())
