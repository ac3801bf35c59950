#!/usr/bin/env bash
# issue 17 pass 5: the d480 slow policy trained with the crop jitter x4 (closed-loop gaze errors are 38 px, the validation residuals 6 px median), then R3 and R4
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
export PATH=.venv/bin:$PATH MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3"
R=work/runs/d480sj
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/d480/config.json work/runs/d480/metrics.json $R/; cp work/runs/d480/checkpoints/*.pt $R/checkpoints/; rm $R/checkpoints/slow.pt; fi
[ -f $R/.done ] || { dualres-train work/shards_d480 -o $R --profile sim --threads 1 --resume --networks slow --epochs 8 --set lr_schedule=constant --set early_stopping_patience=2 --fovea-jitter-scale 4 $RECIPE > $R.log 2>&1 && touch $R/.done; }

( [ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -q > $R.r4.log 2>&1 ) &
wait
date; echo done
