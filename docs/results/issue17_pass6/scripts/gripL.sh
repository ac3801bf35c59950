#!/usr/bin/env bash
# issue 17 pass 6: the gripper trained 20 capped epochs, cosine (as the slow policy), on a copy of final6
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true"
LONG="--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
R=work/runs/d480gL
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/final6/config.json work/runs/final6/metrics.json $R/; cp work/runs/final6/checkpoints/*.pt $R/checkpoints/; rm $R/checkpoints/gripper.pt; fi
[ -f $R/.done ] || { nice -n 10 dualres-train work/shards_d480 -o $R --profile sim --threads 1 --resume --networks gripper $LONG $RECIPE > $R.log 2>&1 && touch $R/.done; }
date; echo trained
