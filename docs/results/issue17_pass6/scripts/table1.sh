#!/usr/bin/env bash
# issue 17 pass 6: Table I rows on the committed run's data: no_recovery_step_predictor (the same
# networks less psi) and no_action_separation (one peripheral slow network for every standard step)
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true"
LONG="--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
A=work/runs/t1_nrsp; N=work/runs/t1_nas
[ -d $A ] || python docs/results/issue17_pass6/scripts/relabel.py models/proposed $A no_recovery_step_predictor
[ -d $N ] || python docs/results/issue17_pass6/scripts/relabel.py models/proposed $N no_action_separation slow
( [ -f $A/eval/report.json ] || dualres-eval $A --trials 20 --max-steps 300 -o $A/eval -q > $A.r4.log 2>&1 ) &
( [ -f $N/.done ] || { dualres-train work/shards_d480 -o $N --ablation no_action_separation --profile sim --threads 1 --resume --networks slow $LONG $RECIPE > $N.log 2>&1 && touch $N/.done; } ) &
wait
[ -f $N/eval/report.json ] || dualres-eval $N --trials 20 --max-steps 300 -o $N/eval -q > $N.r4.log 2>&1
date; echo done
