"""How much a LeRobot round trip changes logs: small topics on the step grid, and frame pixels.

    dualres-annotate sample_logs/*.mcap -o /tmp/rt/ann -q
    dualres-export sample_logs/*.mcap --annotations /tmp/rt/ann --format lerobot -o /tmp/rt/ds -q
    dualres-import lerobot /tmp/rt/ds -o /tmp/rt/logs -q
    python bench/roundtrip_pixels.py sample_logs /tmp/rt/logs

For every log in the first folder, the log of the same name in the second is loaded on the step
grid; prints the largest difference of each small-topic array and the mean absolute pixel
difference (0..255, over both cameras' every frame pair).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from dualres.data.io.episode import load_episode

ARRAYS = ("t_ns", "ee_position", "ee_orientation", "joints", "gripper_command", "gripper_opening")


def main(original: Path, imported: Path) -> None:
    errors: list[float] = []
    for a_path in sorted(original.glob("*.mcap")):
        a, b = load_episode(a_path), load_episode(imported / a_path.name)
        diffs = {
            name: float(np.nanmax(np.abs(getattr(a, name) - getattr(b, name)), initial=0.0))
            for name in ARRAYS
        }
        gaze = max(
            float(np.abs(a.gaze_left[a.gaze_left_valid] - b.gaze_left[a.gaze_left_valid]).max()),
            float(
                np.abs(a.gaze_right[a.gaze_right_valid] - b.gaze_right[a.gaze_right_valid]).max()
            ),
        )
        same = (
            a.joint_names == b.joint_names
            and (a.gaze_left_valid == b.gaze_left_valid).all()
            and [(e.kind, e.log_time_ns) for e in a.events]
            == [(e.kind, e.log_time_ns) for e in b.events]
            and a.left_calibration == b.left_calibration
        )
        with a.frames() as fa, b.frames() as fb:
            for (_, la, ra), (_, lb, rb) in zip(fa, fb, strict=True):
                errors += [np.abs(la.astype(int) - lb).mean(), np.abs(ra.astype(int) - rb).mean()]
        shown = ", ".join(f"{k} {v:.2g}" for k, v in diffs.items())
        print(
            f"{a_path.name}: {len(a)} steps; max |diff|: {shown}, gaze {gaze:.2g} px; "
            f"joint names, gaze validity, events, calibration equal: {same}"
        )
    print(
        f"frames: mean absolute difference {np.mean(errors):.3f} grey levels "
        f"(worst frame {np.max(errors):.3f}) over {len(errors)} frames"
    )


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
