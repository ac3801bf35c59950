#!/usr/bin/env bash
# issue 17 pass 6: the pose standardised (proprio_normalisation) for the gripper (d480rp) and, in
# parallel, for the slow policy (d480rs), each on a copy of d480r; then R4 --frames jpeg
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true"
SHORT="--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2"
LONG="--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
copy() { if [ ! -d $1 ]; then mkdir -p $1/checkpoints; cp work/runs/d480r/config.json work/runs/d480r/metrics.json $1/; cp work/runs/d480r/checkpoints/*.pt $1/checkpoints/; rm $1/checkpoints/$2.pt; fi; }
copy work/runs/d480rp gripper
copy work/runs/d480rs slow
( [ -f work/runs/d480rp/.done ] || { dualres-train work/shards_d480 -o work/runs/d480rp --profile sim --threads 1 --resume --networks gripper $SHORT $RECIPE > work/runs/d480rp.log 2>&1 && touch work/runs/d480rp/.done; } ) &
( [ -f work/runs/d480rs/.done ] || { dualres-train work/shards_d480 -o work/runs/d480rs --profile sim --threads 1 --resume --networks slow $LONG $RECIPE > work/runs/d480rs.log 2>&1 && touch work/runs/d480rs/.done; } ) &
wait
date; echo trained
R=work/runs/d480rp
[ -f $R/eval_jpeg/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --frames jpeg -o $R/eval_jpeg -q > $R.r4.log 2>&1 &
R=work/runs/d480rps
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/d480rp/config.json work/runs/d480rp/metrics.json $R/; cp work/runs/d480rp/checkpoints/*.pt $R/checkpoints/; cp work/runs/d480rs/checkpoints/slow.pt $R/checkpoints/; fi
[ -f $R/eval_jpeg/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --frames jpeg -o $R/eval_jpeg -q > $R.r4.log 2>&1 &
wait
date; echo evaluated
