#!/usr/bin/env bash
# issue 17 pass 7: the fast policy also sees the pose and its Fourier features (fp6), on a copy of
# the committed run; R4 on the 20 seeds and the 20 more
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper,fast --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true --set proprio_fourier_octaves=6"
SHORT="--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2"
R=work/runs/fp6
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp models/proposed/config.json models/proposed/metrics.json $R/; cp models/proposed/checkpoints/*.pt $R/checkpoints/; rm $R/checkpoints/fast.pt; fi
[ -f $R/.done ] || { dualres-train work/shards_d480 -o $R --profile sim --threads 1 --resume --networks fast $SHORT $RECIPE > $R.log 2>&1 && touch $R/.done; }
( [ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -o $R/eval -q > $R.r4.log 2>&1 ) &
( [ -f $R/eval_more/report.json ] || dualres-eval $R --trials 20 --seed-offset 100020 --max-steps 300 -o $R/eval_more -q > $R.more.log 2>&1 ) &
wait; date; echo done
