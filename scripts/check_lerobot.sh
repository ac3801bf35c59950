#!/usr/bin/env bash
# Check the LeRobot bridge against the real `lerobot` package, in a virtual environment of its
# own (.venv-lerobot; lerobot pins an older torch than dualres, so the two never share one) in
# which `lerobot-train` starts:
#  1. export sample_logs/ with `dualres-export --format lerobot`, load it with
#     LeRobotDataset(repo_id, root=DATASET), iterate every frame (decoding both videos), and check
#     that every non-image observation.* feature is a float tensor;
#  2. train a stock ACT policy with `lerobot-train` for a few steps (CPU, no pretrained backbone)
#     on an unmodified export at a small --image-size, and check that it saved a checkpoint;
#  3. remove a feature from that export with `lerobot-edit-dataset` (which drops
#     meta/dualres.json) and import the result with `dualres-import lerobot`, no map, with the
#     calibration the cameras' features carry and the task events the frames carry;
#  4. write a small dataset with lerobot's own writer (LeRobotDataset.create / add_frame /
#     save_episode), import it with `dualres-import lerobot --map`, then annotate, export and
#     viz the imported logs;
#  5. write an ALOHA-shaped dataset with lerobot's own writer: one camera (cam_high), 14 joint
#     values as state and action, no Cartesian pose (and an AV-ALOHA-style left_eye gaze);
#     import it with docs/lerobot-aloha.toml (the pose by forward kinematics of
#     tests/lerobot/fixtures/two_arms.xml, which has Menagerie ALOHA's joint and site names),
#     then validate, annotate, export --variant mono and viz the one-camera logs, and check that
#     a stereo variant refuses them in one line.
# Usage: scripts/check_lerobot.sh [WORKDIR]   (default: a fresh temporary folder)
# Environment: LEROBOT_SPEC (default "lerobot>=0.4,<0.7"), LEROBOT_PYTHON (an interpreter for
# the venv), LEROBOT_VENV (default .venv-lerobot), TRAIN_STEPS (default 3), TRAIN_SIZE (the
# --image-size of the training export, default 128x72). Exit 0 when all checks pass, 1 when a check
# fails, 3 when lerobot cannot be installed here (the reason is printed).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
VENV=${LEROBOT_VENV:-.venv-lerobot}
SPEC=${LEROBOT_SPEC:-"lerobot>=0.4,<0.7"}
WORK=${1:-$(mktemp -d -t dualres-lerobot-XXXX)}
mkdir -p "$WORK"
export MUJOCO_GL=${MUJOCO_GL:-egl}
say() { echo "check_lerobot: $*" >&2; }

[ -x .venv/bin/dualres-export ] || bash scripts/setup.sh

# -- the interpreter: lerobot 0.6.x needs Python 3.12; 0.4.x runs on 3.10+ ---------------------
runs() { "$1" -c 'import sys, venv' >/dev/null 2>&1; }
python_for() {  # an interpreter of version $1 (e.g. 3.12) that really runs (pyenv shims may not)
  local c
  for c in "python$1" /root/.pyenv/versions/"$1"*/bin/python3 /usr/bin/python"$1" /usr/local/bin/python"$1"; do
    c=$(command -v "$c" 2>/dev/null || true)
    [ -n "$c" ] && runs "$c" && { echo "$c"; return 0; }
  done
  return 1
}
pick_python() {
  if [ -n "${LEROBOT_PYTHON:-}" ]; then echo "$LEROBOT_PYTHON"; return; fi
  python_for 3.12 || python_for 3.11 || echo python3
}

# -- torch without CUDA: a plain `pip install lerobot` on Linux pulls a CUDA torch of several GB, so
#    torch is always pinned: a CPU wheel on this machine's disk (/opt/wheels) first, else the
#    PyTorch CPU index with lerobot's own pins --------------------------------------------------
TRAIN_DEPS=("pyserial>=3.5,<4" "diffusers>=0.27.2,<0.36")  # lerobot-train imports both at start-up
install_lerobot() {
  local py pip wheel tag
  wheel=$(ls /opt/wheels/torch-*+cpu-cp3*-*.whl 2>/dev/null | head -1 || true)
  if [ -z "$wheel" ]; then
    py=$(pick_python)
    say "creating $VENV with $py ($("$py" --version 2>&1)); torch from the PyTorch CPU index"
    "$py" -m venv "$VENV"; pip="$VENV/bin/pip"; "$pip" install -q --upgrade pip
    if ! "$pip" install -q --index-url https://download.pytorch.org/whl/cpu \
        "torch>=2.2.1,<2.11" "torchvision>=0.21,<0.26" 2>"$WORK/torch-cpu-index.log"; then
      say "no CPU torch from the PyTorch CPU index ($(tail -1 "$WORK/torch-cpu-index.log")) and none on disk; a plain install would pull a CUDA torch of several GB: not attempted"
      return 3
    fi
    "$pip" install -q "$SPEC" "${TRAIN_DEPS[@]}" && return 0
    say "pip install $SPEC failed"; return 3
  fi
  # a CPU torch wheel on disk, with lerobot installed beside it without its torch pin (torch newer
  # than lerobot asks for: stated in the output)
  tag=$(basename "$wheel" | sed -E 's/.*-cp3([0-9]+)-.*/3.\1/')   # the wheel's Python, e.g. 3.11
  py=$(python_for "$tag") || { say "$wheel needs Python $tag, which is not here"; return 3; }
  say "creating $VENV with Python $tag for $wheel"
  rm -rf "$VENV"; "$py" -m venv "$VENV"; pip="$VENV/bin/pip"; "$pip" install -q --upgrade pip
  local tv
  tv=$(basename "$wheel" | sed -E 's/torch-2\.([0-9]+)\..*/\1/')   # torch 2.N <-> torchvision 0.(N+15)
  say "using $wheel, torchvision 0.$((tv + 15)).* and torchcodec 0.$tv.* without their CUDA dependencies"
  "$pip" install -q "$wheel" numpy pillow || return 3
  "$pip" install -q --no-deps "torchvision==0.$((tv + 15)).*" "torchcodec==0.$tv.*" || return 3
  # torchcodec decodes with the system's FFmpeg libraries (Debian 12: FFmpeg 5.1)
  if ! ldconfig -p | grep -q libavcodec; then
    say "installing FFmpeg's libraries for torchcodec (apt-get)"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libavcodec59 libavformat59 libavutil57 \
      libswscale6 libswresample4 libavdevice59 libavfilter8 >/dev/null || return 3
  fi
  "$pip" install -q --no-deps "$SPEC" || return 3
  # what `lerobot.datasets` and `lerobot-train` import (lerobot's own pins, minus torch: torch is
  # installed, and pip keeps it as long as every pin below accepts it)
  "$pip" install -q "datasets>=4,<5" "huggingface-hub[hf-transfer]>=0.34.2,<0.36" "av>=15,<16" \
    "jsonlines>=4,<5" "packaging>=24.2,<26" "draccus==0.10.0" "termcolor>=2.4,<4" "einops>=0.8,<0.9" \
    "deepdiff>=7,<9" "imageio[ffmpeg]>=2.34,<3" "gymnasium>=1.1.1,<2" "opencv-python-headless>=4.9,<4.13" \
    "accelerate>=1.10,<2" "${TRAIN_DEPS[@]}" "pandas" "pyarrow" "safetensors" "fsspec" "tqdm" \
    "torch==$(basename "$wheel" | sed -E 's/torch-([^-]+)-.*/\1/')" || return 3
  # PyPI's torchvision is a CUDA build: beside a CPU torch its C ops cannot load, and
  # torchvision/_meta_registrations.py then fails on the two ops it registers unguarded
  # (torchvision::nms, torchvision::qnms). Declaring their schemas at start-up lets `import torchvision` work;
  # lerobot uses torchvision.transforms and the ResNet models, never these two ops.
  local site
  site=$("$VENV/bin/python" -c 'import sysconfig;print(sysconfig.get_paths()["purelib"])')
  cat > "$site/dualres_torchvision_shim.py" <<'PY'
try:
    import torch

    for op in ("nms", "qnms"):
        torch.library.define(f"torchvision::{op}", "(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
except Exception:  # already defined (torchvision's own ops loaded): nothing to do
    pass
PY
  echo "import dualres_torchvision_shim" > "$site/dualres_torchvision_shim.pth"
  say "installed a start-up shim for torchvision::nms/qnms (torchvision's C ops need a CUDA torch)"
}

# the environment is reused while lerobot-train can start in it (its imports include serial and diffusers)
if ! "$VENV/bin/python" -c "import lerobot.datasets.lerobot_dataset, lerobot.scripts.lerobot_train, serial, diffusers" 2>/dev/null; then
  rm -rf "$VENV"
  rc=0; install_lerobot || rc=$?
  if [ "$rc" -ne 0 ]; then say "lerobot could not be installed here (see above)"; exit 3; fi
fi
LR="$VENV/bin/python"
say "$("$LR" -c 'import importlib.metadata as m
print(", ".join(f"{p} {m.version(p)}" for p in ("lerobot", "torch", "torchvision", "torchcodec", "av")))' 2>/dev/null)"

# -- 1. dualres -> LeRobot ----------------------------------------------------------------------
.venv/bin/dualres-annotate sample_logs/*.mcap -o "$WORK/annotations" -q >/dev/null
.venv/bin/dualres-export sample_logs/*.mcap --annotations "$WORK/annotations" --format lerobot \
  -o "$WORK/dataset" -q --force
"$LR" - "$WORK/dataset" <<'EOF'
import sys, time
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root = sys.argv[1]
t0 = time.perf_counter()
ds = LeRobotDataset("dualres/sample_logs", root=root)  # lerobot's default video backend
n = 0
for i in range(len(ds)):
    item = ds[i]
    n += 1
left, right = item["observation.images.left"], item["observation.images.right"]
print(f"lerobot loaded {root} (video backend {ds.video_backend}): {ds.num_episodes} episodes, {len(ds)} frames, fps {ds.fps}; "
      f"iterated {n} frames in {time.perf_counter() - t0:.1f} s; last frame: left {tuple(left.shape)} "
      f"{left.dtype} in [{float(left.min()):.3f}, {float(left.max()):.3f}], right {tuple(right.shape)}; "
      f"gaze {item['observation.gaze'].tolist()}, is_fast {bool(item['is_fast'])}, "
      f"action {[round(v, 5) for v in item['action'].tolist()]}")
assert n == ds.meta.total_frames
import torch
not_float = {k: str(v.dtype) for k, v in item.items() if k.startswith("observation.")
             and isinstance(v, torch.Tensor) and not v.is_floating_point()}
assert not not_float, f"observation.* features a normaliser cannot take: {not_float}"
print(f"observation.state {tuple(item['observation.state'].shape)} = {ds.meta.features['observation.state']['names']}; "
      f"left_eye {item['left_eye'].tolist()}, right_eye {item['right_eye'].tolist()}")
EOF

# -- 2. lerobot-train on a stock export ---------------------------------------------------------
STEPS=${TRAIN_STEPS:-3}
SIZE=${TRAIN_SIZE:-128x72}
.venv/bin/dualres-export sample_logs/*.mcap --annotations "$WORK/annotations" --format lerobot \
  -o "$WORK/dataset_small" --image-size "$SIZE" --robot-type dualres_sim_arm -q --force
rm -rf "$WORK/train"
t0=$(date +%s)
"$VENV/bin/lerobot-train" --policy.type=act --policy.device=cpu \
  --policy.pretrained_backbone_weights=null --policy.push_to_hub=false \
  --dataset.repo_id=dualres/sample_logs --dataset.root="$WORK/dataset_small" \
  --batch_size=2 --steps="$STEPS" --save_freq="$STEPS" --log_freq=1 --num_workers=0 \
  --wandb.enable=false --output_dir="$WORK/train" >"$WORK/train.log" 2>&1 \
  || { tail -20 "$WORK/train.log" >&2; say "lerobot-train failed (log: $WORK/train.log)"; exit 1; }
checkpoint="$WORK/train/checkpoints/$(printf %06d "$STEPS")/pretrained_model/model.safetensors"
[ -s "$checkpoint" ] || { say "lerobot-train saved no checkpoint ($checkpoint)"; exit 1; }
say "lerobot-train (ACT, $SIZE, batch 2) ran $STEPS steps in $(( $(date +%s) - t0 )) s and saved $checkpoint"
grep -o 'step:[0-9]* .*loss:[0-9.]* .*updt_s:[0-9.]*' "$WORK/train.log" \
  | sed -E 's/.*(step:[0-9]+).*(loss:[0-9.]+).*(updt_s:[0-9.]+).*/  \1 \2 \3/' >&2

# -- 3. an export edited by LeRobot's tools re-imports without a map ------------------------------
rm -rf "$WORK/edit_src"; cp -r "$WORK/dataset_small" "$WORK/edit_src"
"$VENV/bin/lerobot-edit-dataset" --repo_id dualres/sample_logs --root "$WORK/edit_src" \
  --new_repo_id edited --operation.type remove_feature \
  --operation.feature_names "['observation.gaze_px']" >"$WORK/edit.log" 2>&1 \
  || { tail -20 "$WORK/edit.log" >&2; say "lerobot-edit-dataset failed"; exit 1; }
[ ! -e "$WORK/edit_src/edited/meta/dualres.json" ] || say "note: lerobot-edit-dataset kept meta/dualres.json"
rm -rf "$WORK/edited_imported"
.venv/bin/dualres-import lerobot "$WORK/edit_src/edited" -o "$WORK/edited_imported" -q
.venv/bin/dualres-validate "$WORK/edited_imported" -q | tail -1
.venv/bin/python - "$WORK/edited_imported" <<'EOF'
import sys
from pathlib import Path
from dualres.data.io.episode import load_episode
logs = sorted(Path(sys.argv[1]).glob("*.mcap"))
episodes = [load_episode(p) for p in logs]
nominal = [p.name for p, e in zip(logs, episodes) if e.metadata.tags.get("calibration") == "nominal"]
assert not nominal, f"the calibration was lost on the way through lerobot-edit-dataset: {nominal}"
c = episodes[0].left_calibration
sources = [load_episode(p) for p in sorted(Path("sample_logs").glob("*.mcap"))]
def steps(e):
    return sorted((e.step_of(ev.log_time_ns), ev.kind) for ev in e.events)
lost = [i for i, (a, b) in enumerate(zip(sources, episodes, strict=True)) if steps(a) != steps(b)]
assert not lost, f"task events lost on the way through lerobot-edit-dataset: episodes {lost}"
print(f"{len(logs)} logs from the edited export, no map; calibration kept: {c.width}x{c.height} px, "
      f"fx {c.fx:.2f}, baseline {episodes[0].right_calibration.baseline_m} m; task events kept: "
      f"{sum(len(e.events) for e in episodes)} at their steps")
EOF

# -- 4. LeRobot -> dualres ----------------------------------------------------------------------
rm -rf "$WORK/lerobot_written"
"$LR" - "$WORK/lerobot_written" <<'EOF'
import sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root = sys.argv[1]
features = {
    "observation.images.zed_cam_left": {"dtype": "video", "shape": (240, 320, 3), "names": ["height", "width", "channel"]},
    "observation.images.zed_cam_right": {"dtype": "video", "shape": (240, 320, 3), "names": ["height", "width", "channel"]},
    "observation.state": {"dtype": "float32", "shape": (7,), "names": None},
    "action": {"dtype": "float32", "shape": (7,), "names": None},
    "left_eye": {"dtype": "float32", "shape": (2,), "names": None},
    "right_eye": {"dtype": "float32", "shape": (2,), "names": None},
    "right_arm_pose": {"dtype": "float32", "shape": (16,), "names": None},
}
ds = LeRobotDataset.create("dualres/written_by_lerobot", fps=10, features=features, root=root, use_videos=True)
rng = np.random.default_rng(0)
for ep in range(2):
    for i in range(30):
        pose = np.eye(4, dtype=np.float32); pose[0, 3] = 0.002 * i * (1 + (i % 5 == 0)); pose[2, 3] = 0.3
        img = np.full((240, 320, 3), (i * 8) % 255, np.uint8)
        ds.add_frame({
            "observation.images.zed_cam_left": img, "observation.images.zed_cam_right": img[:, ::-1].copy(),
            "observation.state": np.r_[np.zeros(6), float(i > 15)].astype(np.float32),
            "action": np.zeros(7, np.float32),
            "left_eye": rng.uniform(-0.5, 0.5, 2).astype(np.float32), "right_eye": rng.uniform(-0.5, 0.5, 2).astype(np.float32),
            "right_arm_pose": pose.reshape(-1), "task": "thread the needle",
        })
    ds.save_episode()
if hasattr(ds, "finalize"):
    ds.finalize()
print(f"lerobot wrote {root}: {ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames")
EOF
cat > "$WORK/written.toml" <<'EOF'
[features]
left_image = "observation.images.zed_cam_left"
right_image = "observation.images.zed_cam_right"
gaze_left = "left_eye"
gaze_right = "right_eye"
ee_pose = "right_arm_pose"
joints = "observation.state"
gripper = "observation.state"
[options.ee_pose]
layout = "matrix4x4"
[options.joints]
indices = [0, 1, 2, 3, 4, 5]
[options.gripper]
index = 6
EOF
rm -rf "$WORK/imported"
.venv/bin/dualres-import lerobot "$WORK/lerobot_written" --map "$WORK/written.toml" -o "$WORK/imported" -q
.venv/bin/dualres-validate "$WORK/imported" -q | tail -1
.venv/bin/dualres-annotate "$WORK/imported"/*.mcap -o "$WORK/imported_annotations" -q | tail -1
.venv/bin/dualres-export "$WORK/imported"/*.mcap --annotations "$WORK/imported_annotations" \
  -o "$WORK/imported_shards" -q --gaze-outside invalid | tail -1
.venv/bin/dualres-viz "$WORK/imported"/*.mcap --annotations "$WORK/imported_annotations" \
  --save "$WORK/imported.rrd" -q | tail -1
# -- 5. a one-camera, joint-space dataset (the ALOHA shape) -> dualres ----------------------------
rm -rf "$WORK/aloha_written"
"$LR" - "$WORK/aloha_written" <<'EOF'
import sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root = sys.argv[1]
motors = [f"{side}_{joint}" for side in ("left", "right") for joint in
          ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")]
features = {
    "observation.images.cam_high": {"dtype": "video", "shape": (240, 320, 3), "names": ["height", "width", "channel"]},
    "observation.state": {"dtype": "float32", "shape": (14,), "names": motors},
    "action": {"dtype": "float32", "shape": (14,), "names": motors},
    "left_eye": {"dtype": "float32", "shape": (2,), "names": None},  # gaze (u, v) in [-1, 1]
}
ds = LeRobotDataset.create("dualres/aloha_one_camera", fps=50, features=features, root=root,
                           robot_type="aloha", use_videos=True)
rng = np.random.default_rng(0)
for ep in range(2):
    q = np.zeros(14, np.float32)
    q[[2, 9]] = 0.4  # both elbows bent (rad)
    for i in range(40):
        q[7] += 0.03 if (i // 5) % 2 == 0 else 0.002  # the right waist: fast and slow runs (rad)
        q[13] = 1.0 if i < 20 else 0.0  # the right gripper: open, then closed
        img = np.zeros((240, 320, 3), np.uint8)
        img[..., 0] = (i * 6) % 255
        img[:, : 8 * i + 8, 1] = 200
        ds.add_frame({
            "observation.images.cam_high": img, "observation.state": q.copy(),
            "action": (q + np.float32(0.01)).astype(np.float32),
            "left_eye": rng.uniform(-0.5, 0.5, 2).astype(np.float32), "task": "transfer the cube",
        })
    ds.save_episode()
if hasattr(ds, "finalize"):
    ds.finalize()
print(f"lerobot wrote {root}: {ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames, "
      f"cameras {ds.meta.video_keys}, observation.state {ds.meta.features['observation.state']['shape']}")
EOF
# the shipped ALOHA map, beside the fixture model at the path it names, with the gaze added
mkdir -p "$WORK/aloha_map/aloha"
cp tests/lerobot/fixtures/two_arms.xml "$WORK/aloha_map/aloha/aloha.xml"
sed 's/^\[features\]$/[features]\ngaze_left = "left_eye"/' docs/lerobot-aloha.toml >"$WORK/aloha_map/aloha.toml"
rm -rf "$WORK/aloha_imported" "$WORK/aloha_annotations" "$WORK/aloha_shards" "$WORK/aloha_dual"
.venv/bin/dualres-import lerobot "$WORK/aloha_written" --map "$WORK/aloha_map/aloha.toml" \
  -o "$WORK/aloha_imported" -q
.venv/bin/dualres-validate "$WORK/aloha_imported" -q
.venv/bin/dualres-annotate "$WORK/aloha_imported"/*.mcap -o "$WORK/aloha_annotations" -q | tail -1
.venv/bin/dualres-export "$WORK/aloha_imported"/*.mcap --annotations "$WORK/aloha_annotations" \
  --variant mono -o "$WORK/aloha_shards" -q | tail -1
rc=0
.venv/bin/dualres-export "$WORK/aloha_imported"/*.mcap --annotations "$WORK/aloha_annotations" \
  --variant dual -o "$WORK/aloha_dual" -q 2>"$WORK/aloha_dual.err" || rc=$?
if [ "$rc" -ne 1 ] || [ "$(wc -l <"$WORK/aloha_dual.err")" -ne 2 ] || grep -q Traceback "$WORK/aloha_dual.err"; then
  cat "$WORK/aloha_dual.err" >&2
  say "--variant dual on the one-camera logs: exit $rc, not one line per log"; exit 1
fi
say "--variant dual refused the one-camera logs (exit $rc): $(head -1 "$WORK/aloha_dual.err")"
.venv/bin/dualres-viz "$WORK/aloha_imported"/*.mcap --annotations "$WORK/aloha_annotations" \
  --save "$WORK/aloha.rrd" -q | tail -1
.venv/bin/python - "$WORK/aloha.rrd" <<'EOF'
import sys
from collections import Counter
from rerun.chunk import RrdReader
reader = RrdReader(sys.argv[1])
rows = Counter()
for store in reader.recordings():
    for chunk in reader.stream(store=store):
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
right = sorted(p for p in rows if "right" in p)
assert rows["/camera/left/image"] == 80 and not right, (rows["/camera/left/image"], right)
print(f"{sys.argv[1]}: {len(reader.recordings())} recordings, /camera/left/image {rows['/camera/left/image']} "
      f"rows, /camera/left/gaze {rows['/camera/left/gaze']}, no right camera entity")
EOF
say "all five checks passed ($WORK)"
