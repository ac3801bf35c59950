#!/usr/bin/env bash
# issue 17 pass 7: Table I rows on the committed run: no_recovery_step_predictor (the same networks
# less psi), no_action_separation (one peripheral slow network for every standard step, the
# committed slow policy's recipe), and the committed run on 20 more held-out seeds
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3 --set gaze_refinement_steps=2 --set proprio_normalisation=true --set proprio_fourier_octaves=6"
LONG="--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
A=work/runs/t7_nrsp; N=work/runs/t7_nas
[ -d $A ] || python docs/results/issue17_pass6/scripts/relabel.py models/proposed $A no_recovery_step_predictor
[ -d $N ] || python docs/results/issue17_pass6/scripts/relabel.py models/proposed $N no_action_separation slow
( [ -f $A/eval/report.json ] || dualres-eval $A --trials 20 --max-steps 300 -o $A/eval -q > $A.r4.log 2>&1
  [ -f work/runs/f6gs/eval_more/report.json ] || dualres-eval work/runs/f6gs --trials 20 --seed-offset 100020 --max-steps 300 -o work/runs/f6gs/eval_more -q > work/runs/f6gs.more.log 2>&1 ) &
( [ -f $N/.done ] || { dualres-train work/shards_d480 -o $N --ablation no_action_separation --profile sim --threads 1 --resume --networks slow $LONG $RECIPE > $N.log 2>&1 && touch $N/.done; }
  [ -f $N/eval/report.json ] || dualres-eval $N --trials 20 --max-steps 300 -o $N/eval -q > $N.r4.log 2>&1 ) &
wait
date; echo done
