"""What one training sample holds: the column names, shapes and dtypes of the shards, in one place.

The one vocabulary of the shard format: export (which writes shards), the dataloader (which reads
them), the manifest and the trainer name a column by these constants. Images are uint8, channels
first: left RGB then right RGB (6 channels; 3 for the mono variant). A leaf module: it imports
nothing, so that every part of the library may use it.
"""

from __future__ import annotations

FORMAT = "dualres-shards"  # the format's name in the manifest and in each Arrow schema's metadata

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
GRIPPER_STATE = "gripper_state"  # () float32, made on read (not stored): the gripper command in
# force when the step's frames were taken, the previous step's (0, open, at an episode's first)
FOVEA_POSITION = "fovea_position"  # (4,) float32, made on read (not stored): the centre of each
# eye's fovea window, [-1, 1] of its image, where the sample's crop was cut (jitter included)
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
# columns the export adds around the sample's own (per-sample shape, dtype in the comment)
FOVEA_ORIGIN = "fovea_origin_px"  # (2 per camera,) int32: top-left corner of each crop, full-res px
FOVEA_CONTEXT = "fovea_context"  # (C, 120+2m, 142+2m) uint8: the fovea with a margin m around it
FOVEA_CONTEXT_ORIGIN = "fovea_context_origin_px"  # (2 per camera,) int32: its top-left corners
GAZE_HELD = "gaze_held"  # bool: the gaze of this step was held from an earlier step (blink)
HALF = "half"  # (C, 360, 640) uint8: the whole frame at half resolution (variant "half")
FULL = "full"  # (C, 720, 1280) uint8, decoded by the dataloader from the two JPEG columns
FULL_JPEG = ("full_left_jpeg", "full_right_jpeg")  # binary: the log's JPEG bytes (variant "full")


# Non-image columns: name -> (per-sample shape, numpy dtype).
VECTOR_COLUMNS: dict[str, tuple[tuple[int, ...], str]] = {
    ACTION: ((6,), "float32"),
    GRIPPER: ((), "float32"),
    GAZE: ((4,), "float32"),
    GAZE_PX: ((4,), "float32"),
    PROPRIO: ((7,), "float32"),
    IS_FAST: ((), "bool"),
    IS_FAILURE: ((), "bool"),
    IS_RECOVERY: ((), "bool"),
    RECOVERY_STEPS_LEFT: ((), "int32"),
    EPISODE_INDEX: ((), "int32"),
    STEP: ((), "int32"),
    LOG_TIME_NS: ((), "int64"),
    GAZE_HELD: ((), "bool"),
}
