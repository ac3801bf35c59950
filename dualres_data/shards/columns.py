"""What one training sample holds: the column names, shapes and dtypes of the shards.

Shared by export (which writes shards), the dataloader (which reads them) and the trainer. Images
are uint8, channels first: left RGB then right RGB (6 channels; 3 for the mono variant).
"""

from __future__ import annotations

PERIPHERY_SIZE = (128, 72)  # (width, height) of each peripheral image
FOVEA_SIZE = (142, 120)  # (width, height) of each foveated crop, full-resolution pixels
FULL_SIZE = (1280, 720)
HALF_SIZE = (640, 360)  # (width, height) of the half-resolution ablation's frames
FOVEA_MARGIN_PX = 48  # context dualres-export keeps around each fovea by default (the crop can
# move by this much around the gaze when dualres-train jitters it; 0 stores the fovea alone)
HALF_FOVEA_SIZE = (71, 60)  # the paper's 10 degrees at 640x360: half of 142x120
ACTION_STD_FLOOR = 1e-6  # every action std is floored here, so dividing by it is always safe

# column -> (per-sample shape, dtype). Image columns are stored flat as fixed-size binary.
PERIPHERY = "periphery"  # (C, 72, 128) uint8
FOVEA = "fovea"  # (C, 120, 142) uint8
ACTION = "action"  # (6,) float32: dx, dy, dz (m) and rotation-vector delta (rad), base frame
GRIPPER = "gripper"  # () float32: command at this step, 0 = open, 1 = closed
GAZE = "gaze"  # (4,) float32: left x, y, right x, y normalised to [-1, 1] of each image
GAZE_PX = "gaze_px"  # (4,) float32: the same in full-resolution pixels
PROPRIO = "proprio"  # (7,) float32: current end-effector position (m) and quaternion xyzw
SIM_STATE = "sim_state"  # (22,) float32: the simulator's privileged state of the step
# (dualres.data.contract.SIM_STATE_FIELDS); only in exports made with --state
IS_FAST = "is_fast"  # bool
IS_FAILURE = "is_failure"  # bool: excluded from policy targets, kept for the recovery classifier
IS_RECOVERY = "is_recovery"  # bool
RECOVERY_STEPS_LEFT = "recovery_steps_left"  # int32
EPISODE = "episode"  # string: the log's stem
EPISODE_INDEX = "episode_index"  # int32
STEP = "step"  # int32
LOG_TIME_NS = "log_time_ns"  # int64
