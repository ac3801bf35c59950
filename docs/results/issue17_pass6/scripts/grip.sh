#!/usr/bin/env bash
# issue 17 pass 6: gripper label variants with the pose standardised, each on a copy of d480r:
# gw15 = grasp window 1.5 mm; cmd = the operator's command (the paper's labels), positive weight 5
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
BASE="--set proprio_networks=slow,gripper --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true"
SHORT="--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2"
copy() { if [ ! -d $1 ]; then mkdir -p $1/checkpoints; cp work/runs/d480r/config.json work/runs/d480r/metrics.json $1/; cp work/runs/d480r/checkpoints/*.pt $1/checkpoints/; rm $1/checkpoints/gripper.pt; fi; }
copy work/runs/d480g15; copy work/runs/d480gc
( [ -f work/runs/d480g15/.done ] || { nice -n 15 dualres-train work/shards_d480 -o work/runs/d480g15 --profile sim --threads 1 --resume --networks gripper $SHORT $BASE --set gripper_labels=grasp_window --set grasp_window_m=0.0015 > work/runs/d480g15.log 2>&1 && touch work/runs/d480g15/.done; } ) &
( [ -f work/runs/d480gc/.done ] || { nice -n 15 dualres-train work/shards_d480 -o work/runs/d480gc --profile sim --threads 1 --resume --networks gripper $SHORT $BASE --set gripper_labels=command --set gripper_positive_weight=5 > work/runs/d480gc.log 2>&1 && touch work/runs/d480gc/.done; } ) &
wait
date; echo trained
