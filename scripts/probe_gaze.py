"""How far the gaze predictor's crops were from the operator's fixation target in closed loop.

    python scripts/probe_gaze.py RUN/eval/rollouts [--json]

For each rollout of ``dualres-eval`` (its seed is in the metadata) the scene is rebuilt (physics
only) and the oracle fixation target of the reach, the thread's grasp point, is projected into
the left camera (``dualres.train.sim_view.oracle_gaze``, what ``--gaze oracle`` crops at). Until
the gripper first closes, the thread lies where the scene put it, so the distance between the
logged ``/rollout/predicted_gaze`` and that point is the predictor's error on the reach. Prints
one line per rollout: the step of the first close, the median left-eye error (px) over the
first 10 steps and over every step before the close, and how far the gaze was from the thread's
line in the left image at the close (the mean of its last 4 steps; the operator's grasp point
lies at a random place along the thread, the distance across it is what the grasp needs).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dualres.data.contract import ROLLOUT_GAZE_TOPIC
from dualres.data.io.episode import load_episode
from dualres.data.io.reader import LogReader
from dualres.data.vision.gaze import EYES, StereoGaze
from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.train.sim_view import oracle_gaze


def probe(path: Path, env: NeedleThreadingEnv) -> dict[str, object]:
    episode = load_episode(path)
    env.reset(int(episode.metadata.seed or 0))
    size = (env.config.width, env.config.height)
    thread = oracle_gaze(env)  # the grasp point in both images, px
    eye = _eye_gaze(env)
    line = _thread_line_px(env)
    with LogReader(path) as reader:
        messages = [m for *_, m in reader.iter_decoded([ROLLOUT_GAZE_TOPIC])]
    gaze = StereoGaze(
        *(
            np.array([[m[f"{name}_x"], m[f"{name}_y"]] for m in messages], np.float64).reshape(
                -1, 2
            )
            for name in EYES
        ),
        size,
    )
    predicted = gaze.left
    closed = np.flatnonzero(episode.gripper_command > 0.5)
    first = int(closed[0]) if closed.size else len(predicted)
    error = np.linalg.norm(predicted[:first] - thread.left, axis=1)
    # up to and with the step of the close: its crop, cut at that step's gaze, made the decision
    upto = gaze.at(slice(0, first + 1))
    nearer = [
        np.linalg.norm(seen - at_eye, axis=1) < np.linalg.norm(seen - at_thread, axis=1)
        for seen, at_eye, at_thread in zip(upto.eyes, eye.eyes, thread.eyes, strict=True)
    ]
    at_eye = nearer[0] | nearer[1]  # either camera's crop
    return {
        "rollout": path.name,
        "first_close_step": first if closed.size else None,
        "median_error_px_first_10": float(np.median(error[:10])) if error.size else None,
        "median_error_px_before_close": float(np.median(error)) if error.size else None,
        # steps up to the first close at which the predictor looked nearer the needle's eye
        # (where the operator looks once the thread is held) than the thread, in either image
        "steps_at_eye_before_close": int(at_eye.sum()),
        "first_step_at_eye": int(np.flatnonzero(at_eye)[0]) if at_eye.any() else None,
        "off_thread_line_px_at_close": (
            float(
                np.min(
                    np.linalg.norm(line - predicted[max(first - 3, 0) : first + 1].mean(0), axis=1)
                )
            )
            if closed.size
            else None
        ),
    }


def _thread_line_px(env: NeedleThreadingEnv) -> np.ndarray:
    """(K, 2) points along the thread as laid out, in the left image (10 per segment), px."""
    from dualres.sim.gaze import CameraView
    from dualres.sim.scene import THREAD_VERTICES, camera_poses

    left_pos, _, rot = camera_poses(env.config)
    view = CameraView(env.calibration[0], left_pos, rot)
    px = [view.project(env.thread_vertex(i)) for i in range(THREAD_VERTICES)]
    pts = np.array([p for p in px if p is not None], np.float64)
    return np.concatenate([np.linspace(a, b, 10) for a, b in zip(pts[:-1], pts[1:], strict=True)])


def _eye_gaze(env: NeedleThreadingEnv) -> StereoGaze:
    """The needle's eye in the left and the right image, px (the needle does not move; NaN in
    an image that cannot see it)."""
    from dualres.sim.gaze import CameraView
    from dualres.sim.scene import camera_poses

    left_pos, right_pos, rot = camera_poses(env.config)
    eyes = []
    for cal, pos in zip(env.calibration, (left_pos, right_pos), strict=True):
        px = CameraView(cal, pos, rot).project(env.eye_frame()[0])
        eyes.append(np.asarray(px if px is not None else [np.nan, np.nan], np.float64))
    return StereoGaze(eyes[0], eyes[1], (env.config.width, env.config.height))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rollouts", type=Path, help="a dualres-eval rollouts/ folder")
    parser.add_argument("--json", action="store_true", help="one JSON document on stdout")
    args = parser.parse_args()
    env = NeedleThreadingEnv(SimConfig(render=False))
    try:
        rows = [probe(p, env) for p in sorted(args.rollouts.glob("*.mcap"))]
    finally:
        env.close()
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    rows = [r for r in rows if r["median_error_px_first_10"] is not None]  # no gaze logged
    for r in rows:
        print(
            f"{r['rollout']}: first close at step {r['first_close_step']}, left-eye error "
            f"{r['median_error_px_first_10']:.0f} px (median of the first 10 steps), "
            f"{r['median_error_px_before_close']:.0f} px (every step before the close), "
            f"nearer the needle's eye than the thread (either image) at "
            f"{r['steps_at_eye_before_close']} steps "
            f"up to the close (first: {r['first_step_at_eye']}), "
            + (
                f"{r['off_thread_line_px_at_close']:.1f} px off the thread's line at the close"
                if r["off_thread_line_px_at_close"] is not None
                else "no close"
            )
        )
    firsts = [r["median_error_px_first_10"] for r in rows]
    if firsts:
        print(
            f"{len(rows)} rollouts: median of the first-10-step errors {np.median(firsts):.0f} px; "
            f"{sum(1 for r in rows if r['steps_at_eye_before_close'])} looked at the needle's eye "
            "by the step the gripper first closed"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
