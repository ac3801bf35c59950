#!/usr/bin/env bash
# issue 17 pass 4: the data-scale point with DART: 480 demonstrations (--dart 0.5, seeds 0-479),
# all eight networks trained on them (gaze: 20 epochs cosine, the second pass's gaze recipe, with the gripper state;
# the rest: the committed recipe + exclude_missed_attempts), R3 and R4 on seeds 100000-100019
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
export PATH=.venv/bin:$PATH MUJOCO_GL=egl
W=work
until [ "$(ls $W/logs_dart2/*.mcap 2>/dev/null | wc -l)" -ge 240 ] && ! pgrep -f "sim record -o work/logs_dart2" >/dev/null; do sleep 30; done
date
[ -f $W/annotations_d480/summary.json ] || dualres-annotate $W/logs_dart/*.mcap $W/logs_dart2/*.mcap -o $W/annotations_d480 -q
date
[ -f $W/shards_d480/manifest.json ] || dualres-export $W/logs_dart/*.mcap $W/logs_dart2/*.mcap --annotations $W/annotations_d480 -o $W/shards_d480 \
  --variant dual --fovea-margin 48 --val-fraction 0.1 --seed 0 -j 2 -q
date
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze"
G=$W/runs/d480
if [ ! -f $G/.gaze_done ]; then
  dualres-train $W/shards_d480 -o $G --profile sim --threads 1 $( [ -f $G/config.json ] && echo --resume ) --networks gaze \
    --epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0 $RECIPE > $W/exp5/d480_gaze.log 2>&1
  touch $G/.gaze_done
fi
date
train_part() {  # $1 run dir, $2 networks; work/exp5/d480_extra.txt: more --set flags, read now
  local R=$1
  local EXTRA; EXTRA=$(cat $W/exp5/d480_extra.txt 2>/dev/null || true)
  if [ ! -f $R/.done ]; then
    if [ ! -f $R/config.json ]; then mkdir -p $R/checkpoints; cp $G/config.json $G/metrics.json $R/; cp $G/checkpoints/gaze.pt $R/checkpoints/; fi
    dualres-train $W/shards_d480 -o $R --profile sim --threads 1 --resume --networks $2 \
      --epochs 8 --set lr_schedule=constant --set early_stopping_patience=2 $RECIPE $EXTRA > $R.log 2>&1
    touch $R/.done
  fi
}
train_part $W/runs/d480a fast,slow,recovery,recovery_steps &
train_part $W/runs/d480b gripper,recovery_classifier,speed_classifier &
wait
date
for n in fast slow recovery recovery_steps; do cp $W/runs/d480a/checkpoints/$n.pt $G/checkpoints/; done
for n in gripper recovery_classifier speed_classifier; do cp $W/runs/d480b/checkpoints/$n.pt $G/checkpoints/; done
cp $W/runs/d480a/config.json $G/config.json
( [ -f $G/eval_oracle/report.json ] || dualres-eval $G --trials 20 --max-steps 300 --gaze oracle -o $G/eval_oracle > $W/exp5/d480_r3.log 2>&1 ) &
( [ -f $G/eval/report.json ] || dualres-eval $G --trials 20 --max-steps 300 > $W/exp5/d480_r4.log 2>&1 ) &
wait
date
echo done
