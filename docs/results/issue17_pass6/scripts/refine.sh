#!/usr/bin/env bash
# issue 17 pass 6: gaze_refine on models/dart480 (d480s), then R4 with --frames jpeg
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
R=work/runs/d480r
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp models/dart480/config.json models/dart480/metrics.json $R/; cp models/dart480/checkpoints/*.pt $R/checkpoints/; fi
[ -f $R/.done ] || { dualres-train work/shards_d480 -o $R --profile sim --threads 1 --resume --networks gaze_refine --set gaze_refinement_steps=2 $RECIPE > $R.log 2>&1 && touch $R/.done; }
date; echo trained
