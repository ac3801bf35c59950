#!/usr/bin/env bash
# issue 17 pass 7: the pose's Fourier features (proprio_fourier_octaves=6) for the gripper (f6g)
# and, in parallel, for the slow policy (f6s), each on a copy of the committed run (d480rps)
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true --set proprio_fourier_octaves=6"
SHORT="--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2"
LONG="--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
copy() { if [ ! -d $1 ]; then mkdir -p $1/checkpoints; cp work/runs/d480rps/config.json work/runs/d480rps/metrics.json $1/; cp work/runs/d480rps/checkpoints/*.pt $1/checkpoints/; rm $1/checkpoints/$2.pt; fi; }
copy work/runs/f6g gripper
copy work/runs/f6s slow
( [ -f work/runs/f6g/.done ] || { dualres-train work/shards_d480 -o work/runs/f6g --profile sim --threads 1 --resume --networks gripper $SHORT $RECIPE > work/runs/f6g.log 2>&1 && touch work/runs/f6g/.done; } ; \
  R=work/runs/f6g; [ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -o $R/eval -q > $R.r4.log 2>&1 ) &
( [ -f work/runs/f6s/.done ] || { dualres-train work/shards_d480 -o work/runs/f6s --profile sim --threads 1 --resume --networks slow $LONG $RECIPE > work/runs/f6s.log 2>&1 && touch work/runs/f6s/.done; } ) &
wait
date; echo trained
R=work/runs/f6gs
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/f6g/config.json work/runs/f6g/metrics.json $R/; cp work/runs/f6g/checkpoints/*.pt $R/checkpoints/; cp work/runs/f6s/checkpoints/slow.pt $R/checkpoints/; fi
[ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -o $R/eval -q > $R.r4.log 2>&1
date; echo evaluated
